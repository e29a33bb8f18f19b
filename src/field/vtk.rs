//! One field frame as a VTK XML ImageData file (`.vti`), for inspection in ParaView.
//!
//! The kernel only builds the bytes; writing them to a file is the caller's business. The grid
//! is written as a flat image (z extent 0) with point data, which matches [`Grid2`]'s
//! node-centred samples and x-fastest order exactly, so no reordering is needed. The values
//! are binary ([`crate::vtk`]), the exact `f32`s.

use crate::field::Grid2;
use crate::vtk::{Doc, Values, xml_attr};

/// A VTK XML ImageData file holding `frame` as the point scalar array `name` on `grid`
/// (origin and spacing in metres, z = 0). `frame` should hold `grid.len()` values; missing
/// values are written as 0 and extra ones are ignored, so the file is always well formed.
pub fn image_data(grid: &Grid2, frame: &[f32], name: &str) -> Vec<u8> {
    // An empty grid has the empty extent "0 -1".
    let ex = grid.nx as i64 - 1;
    let ey = grid.ny as i64 - 1;
    let extent = format!("0 {ex} 0 {ey} 0 0");
    let [ox, oy] = grid.origin;
    let c = grid.cell;
    let values: Vec<f32> = (0..grid.len())
        .map(|k| frame.get(k).copied().unwrap_or(0.0))
        .collect();
    let mut doc = Doc::new();
    let array = doc.array(Some(name), 1, Values::F32(&values));
    let body = format!(
        "<ImageData WholeExtent=\"{extent}\" Origin=\"{ox} {oy} 0\" Spacing=\"{c} {c} {c}\">\n\
         <Piece Extent=\"{extent}\">\n<PointData Scalars=\"{}\">\n{array}\n</PointData>\n\
         </Piece>\n</ImageData>\n",
        xml_attr(name)
    );
    doc.finish("ImageData", &body)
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
        let text = String::from_utf8_lossy(&doc).into_owned();
        assert!(text.starts_with("<?xml version=\"1.0\"?>\n<VTKFile type=\"ImageData\""));
        assert!(text.contains("WholeExtent=\"0 2 0 1 0 0\""));
        assert!(text.contains("Origin=\"0.5 -0.25 0\" Spacing=\"0.125 0.125 0.125\""));
        assert!(text.contains("Name=\"density &lt;V&gt;\""));
        assert!(doc.ends_with(b"</VTKFile>\n"));
        // The array holds the values exactly, x fastest.
        let back = crate::vtk::inflate_at(&doc, crate::vtk::offset_after(&doc, "<PointData"));
        let want: Vec<u8> = frame.iter().flat_map(|v| v.to_le_bytes()).collect();
        assert_eq!(back, want);
        // A short frame is padded with zeros.
        let short = image_data(&g, &[1.0], "v");
        let back = crate::vtk::inflate_at(&short, crate::vtk::offset_after(&short, "<PointData"));
        assert_eq!(back.len(), 6 * 4);
        assert_eq!(&back[4..], &[0u8; 20]);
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
        assert!(String::from_utf8_lossy(&doc).contains("WholeExtent=\"0 -1 0 -1 0 0\""));
    }
}
