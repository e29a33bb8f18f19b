//! Text exports of a [`Simulation`] for external viewers (spreadsheets, ParaView). Pure: every
//! function returns the file's contents; the caller writes them.

use std::fmt::Write;

use super::{KIND_DUMMY, Simulation};

fn kind_name(kind: u8) -> &'static str {
    if kind == KIND_DUMMY { "dummy" } else { "wall" }
}

/// One frame as CSV with header `x,y,vx,vy,p,kind`: the fluid particles (kind `fluid`), then
/// the wall and dummy particles (kind `wall` / `dummy`) with zero velocity and pressure 0
/// (boundary pressure is not stored). Panics if `frame` is out of range.
pub fn frame_csv(sim: &Simulation, frame: usize) -> String {
    let f = &sim.frames[frame];
    let b = &sim.boundary;
    let mut s = String::with_capacity((f.x.len() + b.x.len()) * 48 + 32);
    s.push_str("x,y,vx,vy,p,kind\n");
    for k in 0..f.x.len() {
        let _ = writeln!(
            s,
            "{},{},{},{},{},fluid",
            f.x[k], f.y[k], f.vx[k], f.vy[k], f.p[k]
        );
    }
    for k in 0..b.x.len() {
        let _ = writeln!(s, "{},{},0,0,0,{}", b.x[k], b.y[k], kind_name(b.kind[k]));
    }
    s
}

/// The frame times as CSV with header `frame,time`.
pub fn index_csv(sim: &Simulation) -> String {
    let mut s = String::from("frame,time\n");
    for (k, f) in sim.frames.iter().enumerate() {
        let _ = writeln!(s, "{k},{}", time_text(f.time));
    }
    s
}

/// A frame time in seconds to 12 decimals (a picosecond), trailing zeros dropped: a time
/// computed as `k · duration / frames` reads as the decimal it stands for (`0.025`, not
/// `0.024999999999999998`).
pub fn time_text(t: f64) -> String {
    let s = format!("{t:.12}");
    let s = s.trim_end_matches('0').trim_end_matches('.');
    if s == "-0" { "0".into() } else { s.into() }
}

/// One frame as a VTK XML UnstructuredGrid (ASCII): every particle (fluid, then boundary) is a
/// vertex cell at z = 0, with point data `velocity` (3 components), `pressure` and `kind`
/// (0 fluid, 1 wall, 2 dummy). Panics if `frame` is out of range.
pub fn frame_vtu(sim: &Simulation, frame: usize) -> String {
    let f = &sim.frames[frame];
    let b = &sim.boundary;
    let (nf, n) = (f.x.len(), f.x.len() + b.x.len());
    let mut s = String::with_capacity(n * 80 + 1024);
    s.push_str("<?xml version=\"1.0\"?>\n");
    s.push_str("<VTKFile type=\"UnstructuredGrid\" version=\"0.1\" byte_order=\"LittleEndian\">\n");
    let _ = writeln!(
        s,
        "<UnstructuredGrid>\n<Piece NumberOfPoints=\"{n}\" NumberOfCells=\"{n}\">"
    );
    s.push_str("<PointData Scalars=\"pressure\" Vectors=\"velocity\">\n");
    s.push_str("<DataArray type=\"Float32\" Name=\"velocity\" NumberOfComponents=\"3\" format=\"ascii\">\n");
    for k in 0..nf {
        let _ = writeln!(s, "{} {} 0", f.vx[k], f.vy[k]);
    }
    for _ in 0..b.x.len() {
        s.push_str("0 0 0\n");
    }
    s.push_str("</DataArray>\n<DataArray type=\"Float32\" Name=\"pressure\" format=\"ascii\">\n");
    for k in 0..nf {
        let _ = writeln!(s, "{}", f.p[k]);
    }
    for _ in 0..b.x.len() {
        s.push_str("0\n");
    }
    s.push_str("</DataArray>\n<DataArray type=\"UInt8\" Name=\"kind\" format=\"ascii\">\n");
    for _ in 0..nf {
        s.push_str("0\n");
    }
    for &kd in &b.kind {
        let _ = writeln!(s, "{kd}");
    }
    s.push_str("</DataArray>\n</PointData>\n<Points>\n");
    s.push_str("<DataArray type=\"Float32\" NumberOfComponents=\"3\" format=\"ascii\">\n");
    for k in 0..nf {
        let _ = writeln!(s, "{} {} 0", f.x[k], f.y[k]);
    }
    for k in 0..b.x.len() {
        let _ = writeln!(s, "{} {} 0", b.x[k], b.y[k]);
    }
    s.push_str("</DataArray>\n</Points>\n<Cells>\n");
    s.push_str("<DataArray type=\"Int32\" Name=\"connectivity\" format=\"ascii\">\n");
    for k in 0..n {
        let _ = writeln!(s, "{k}");
    }
    s.push_str("</DataArray>\n<DataArray type=\"Int32\" Name=\"offsets\" format=\"ascii\">\n");
    for k in 1..=n {
        let _ = writeln!(s, "{k}");
    }
    // VTK_VERTEX = 1.
    s.push_str("</DataArray>\n<DataArray type=\"UInt8\" Name=\"types\" format=\"ascii\">\n");
    for _ in 0..n {
        s.push_str("1\n");
    }
    s.push_str("</DataArray>\n</Cells>\n</Piece>\n</UnstructuredGrid>\n</VTKFile>\n");
    s
}

fn xml_escape(v: &str) -> String {
    v.replace('&', "&amp;")
        .replace('"', "&quot;")
        .replace('<', "&lt;")
        .replace('>', "&gt;")
}

/// A ParaView collection (`.pvd`) listing `(time, file)` entries in the given order.
pub fn pvd(entries: &[(f64, String)]) -> String {
    let mut s = String::from(
        "<?xml version=\"1.0\"?>\n<VTKFile type=\"Collection\" version=\"0.1\" \
         byte_order=\"LittleEndian\">\n<Collection>\n",
    );
    for (t, file) in entries {
        let _ = writeln!(
            s,
            "<DataSet timestep=\"{}\" group=\"\" part=\"0\" file=\"{}\"/>",
            time_text(*t),
            xml_escape(file)
        );
    }
    s.push_str("</Collection>\n</VTKFile>\n");
    s
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mps::{BoundaryParticles, ParticleFrame};

    fn tiny() -> Simulation {
        Simulation {
            l0: 0.01,
            tank: [1.0, 0.5],
            n0_density: 6.5,
            n0_laplacian: 19.0,
            lambda: 2.4e-4,
            boundary: BoundaryParticles {
                x: vec![-0.005, -0.015],
                y: vec![0.0, 0.0],
                kind: vec![1, 2],
            },
            frames: vec![ParticleFrame {
                time: 0.5,
                x: vec![0.1],
                y: vec![0.2],
                vx: vec![1.5],
                vy: vec![-2.0],
                p: vec![100.0],
            }],
            stats: vec![],
            removed: 0,
        }
    }

    #[test]
    fn csv_rows_and_kinds() {
        let csv = frame_csv(&tiny(), 0);
        let lines: Vec<&str> = csv.lines().collect();
        assert_eq!(lines[0], "x,y,vx,vy,p,kind");
        assert_eq!(lines[1], "0.1,0.2,1.5,-2,100,fluid");
        assert_eq!(lines[2], "-0.005,0,0,0,0,wall");
        assert_eq!(lines[3], "-0.015,0,0,0,0,dummy");
        assert_eq!(index_csv(&tiny()), "frame,time\n0,0.5\n");
        assert_eq!(time_text(1.2 / 48.0), "0.025");
        assert_eq!(1.2 / 48.0, 0.024999999999999998, "the case this is for");
        assert_eq!(time_text(0.0), "0");
        assert_eq!(time_text(2.0), "2");
        assert_eq!(time_text(1e-13), "0");
        assert_eq!(time_text(7.0 / 3.0), "2.333333333333");
    }

    #[test]
    fn vtu_and_pvd_are_consistent() {
        let v = frame_vtu(&tiny(), 0);
        assert!(v.contains("NumberOfPoints=\"3\" NumberOfCells=\"3\""));
        assert_eq!(v.matches("<DataArray").count(), 7);
        assert_eq!(v.matches("</DataArray>").count(), 7);
        assert!(v.contains("1.5 -2 0\n"));
        let p = pvd(&[(0.0, "f_0.vtu".into()), (0.5, "a&b.vtu".into())]);
        assert!(p.contains("timestep=\"0.5\""));
        assert!(p.contains("file=\"a&amp;b.vtu\""));
        assert_eq!(p.matches("<DataSet").count(), 2);
    }
}
