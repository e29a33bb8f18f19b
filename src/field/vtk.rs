//! One field frame as a VTK XML ImageData document (`.vti`), for inspection in ParaView.
//!
//! The kernel only builds the text; writing it to a file is the caller's business. The grid is
//! written as a flat image (z extent 0) with point data, which matches [`Grid2`]'s node-centred
//! samples and x-fastest order exactly, so no reordering is needed.

use std::fmt::Write;

use crate::field::Grid2;

/// Escapes the XML special characters of an attribute value.
fn xml_attr(s: &str) -> String {
    let mut out = String::with_capacity(s.len());
    for ch in s.chars() {
        match ch {
            '&' => out.push_str("&amp;"),
            '<' => out.push_str("&lt;"),
            '>' => out.push_str("&gt;"),
            '"' => out.push_str("&quot;"),
            '\'' => out.push_str("&apos;"),
            c => out.push(c),
        }
    }
    out
}

/// A VTK XML ImageData document (ASCII) holding `frame` as the point scalar array `name` on
/// `grid` (origin and spacing in metres, z = 0). Values are written in shortest round-trip
/// decimal form, so reading them back gives the same `f32`s. `frame` should hold
/// `grid.len()` values; missing values are written as 0 and extra ones are ignored, so the
/// document is always well formed.
pub fn image_data(grid: &Grid2, frame: &[f32], name: &str) -> String {
    let name = xml_attr(name);
    // An empty grid has the empty extent "0 -1".
    let ex = grid.nx as i64 - 1;
    let ey = grid.ny as i64 - 1;
    let extent = format!("0 {ex} 0 {ey} 0 0");
    let [ox, oy] = grid.origin;
    let c = grid.cell;
    let mut s = String::with_capacity(64 * 12 + grid.len() * 12);
    // `write!` into a String cannot fail.
    let _ = writeln!(s, "<?xml version=\"1.0\"?>");
    let _ = writeln!(
        s,
        "<VTKFile type=\"ImageData\" version=\"1.0\" byte_order=\"LittleEndian\">"
    );
    let _ = writeln!(
        s,
        "  <ImageData WholeExtent=\"{extent}\" Origin=\"{ox} {oy} 0\" Spacing=\"{c} {c} {c}\">"
    );
    let _ = writeln!(s, "    <Piece Extent=\"{extent}\">");
    let _ = writeln!(s, "      <PointData Scalars=\"{name}\">");
    let _ = writeln!(
        s,
        "        <DataArray type=\"Float32\" Name=\"{name}\" NumberOfComponents=\"1\" format=\"ascii\">"
    );
    let nx = grid.nx.max(1);
    for k in 0..grid.len() {
        let v = frame.get(k).copied().unwrap_or(0.0);
        let sep = if k % nx == 0 { "          " } else { " " };
        let _ = write!(s, "{sep}{v}");
        if k % nx == nx - 1 {
            s.push('\n');
        }
    }
    let _ = writeln!(s, "        </DataArray>");
    let _ = writeln!(s, "      </PointData>");
    let _ = writeln!(s, "    </Piece>");
    let _ = writeln!(s, "  </ImageData>");
    let _ = writeln!(s, "</VTKFile>");
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn document_has_extent_spacing_and_all_values_in_order() {
        let g = Grid2 {
            origin: [0.5, -0.25],
            cell: 0.125,
            nx: 3,
            ny: 2,
        };
        let frame = [0.0, 1.5, -2.25, 3.0e-7, 4.0, 0.1];
        let doc = image_data(&g, &frame, "density <V>");
        assert!(doc.starts_with("<?xml version=\"1.0\"?>\n<VTKFile type=\"ImageData\""));
        assert!(doc.contains("WholeExtent=\"0 2 0 1 0 0\""));
        assert!(doc.contains("Origin=\"0.5 -0.25 0\" Spacing=\"0.125 0.125 0.125\""));
        assert!(doc.contains("Name=\"density &lt;V&gt;\""));
        assert!(doc.trim_end().ends_with("</VTKFile>"));
        // The values between the DataArray tags read back exactly, x fastest.
        let body = doc.split("format=\"ascii\">").nth(1).unwrap();
        let body = body.split("</DataArray>").next().unwrap();
        let back: Vec<f32> = body
            .split_whitespace()
            .map(|t| t.parse().unwrap())
            .collect();
        assert_eq!(back, frame);
        // Two rows of three.
        assert_eq!(body.trim().lines().count(), 2);
        // A short frame stays well formed.
        let short = image_data(&g, &[1.0], "v");
        let body = short.split("format=\"ascii\">").nth(1).unwrap();
        let body = body.split("</DataArray>").next().unwrap();
        assert_eq!(body.split_whitespace().count(), 6);
    }

    #[test]
    fn empty_grid_has_empty_extent() {
        let g = Grid2 {
            origin: [0.0, 0.0],
            cell: 1.0,
            nx: 0,
            ny: 0,
        };
        let doc = image_data(&g, &[], "v");
        assert!(doc.contains("WholeExtent=\"0 -1 0 -1 0 0\""));
    }
}
