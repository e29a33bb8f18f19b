//! Exports of a [`Simulation`] for external viewers (CSV for spreadsheets, VTK for ParaView). Pure: every
//! function returns the file's contents; the caller writes them.

use std::fmt::Write;

use super::{KIND_DUMMY, Simulation};
use crate::vtk::{Doc, Values, xml_attr};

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

/// One frame as a VTK XML UnstructuredGrid (binary, [`crate::vtk`]): every particle (fluid,
/// then boundary) is a vertex cell at z = 0, with point data `velocity` (3 components),
/// `pressure` and `kind` (0 fluid, 1 wall, 2 dummy). Panics if `frame` is out of range.
pub fn frame_vtu(sim: &Simulation, frame: usize) -> Vec<u8> {
    let f = &sim.frames[frame];
    let b = &sim.boundary;
    let (nf, n) = (f.x.len(), f.x.len() + b.x.len());
    let mut velocity = Vec::with_capacity(3 * n);
    let mut points = Vec::with_capacity(3 * n);
    for k in 0..nf {
        velocity.extend([f.vx[k], f.vy[k], 0.0]);
        points.extend([f.x[k], f.y[k], 0.0]);
    }
    for k in 0..b.x.len() {
        velocity.extend([0.0; 3]);
        points.extend([b.x[k], b.y[k], 0.0]);
    }
    let mut pressure = f.p.clone();
    pressure.resize(n, 0.0);
    let mut kind = vec![0u8; nf];
    kind.extend(&b.kind);
    let ids: Vec<i32> = (0..n as i32).collect();
    let offsets: Vec<i32> = (1..=n as i32).collect();
    // VTK_VERTEX = 1.
    let types = vec![1u8; n];
    let mut doc = Doc::new();
    let arrays = [
        doc.array(Some("velocity"), 3, Values::F32(&velocity)),
        doc.array(Some("pressure"), 1, Values::F32(&pressure)),
        doc.array(Some("kind"), 1, Values::U8(&kind)),
        doc.array(None, 3, Values::F32(&points)),
        doc.array(Some("connectivity"), 1, Values::I32(&ids)),
        doc.array(Some("offsets"), 1, Values::I32(&offsets)),
        doc.array(Some("types"), 1, Values::U8(&types)),
    ];
    let [v, p, k, pts, conn, offs, ty] = arrays;
    let body = format!(
        "<UnstructuredGrid>\n<Piece NumberOfPoints=\"{n}\" NumberOfCells=\"{n}\">\n\
         <PointData Scalars=\"pressure\" Vectors=\"velocity\">\n{v}\n{p}\n{k}\n</PointData>\n\
         <Points>\n{pts}\n</Points>\n<Cells>\n{conn}\n{offs}\n{ty}\n</Cells>\n</Piece>\n\
         </UnstructuredGrid>\n"
    );
    doc.finish("UnstructuredGrid", &body)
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
            xml_attr(file)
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
        let file = frame_vtu(&tiny(), 0);
        let v = String::from_utf8_lossy(&file).into_owned();
        assert!(v.contains("NumberOfPoints=\"3\" NumberOfCells=\"3\""));
        assert_eq!(v.matches("<DataArray").count(), 7);
        let floats = |after: &str| -> Vec<f32> {
            crate::vtk::inflate_at(&file, crate::vtk::offset_after(&file, after))
                .chunks_exact(4)
                .map(|b| f32::from_le_bytes(b.try_into().unwrap()))
                .collect()
        };
        // The fluid particle first, then the wall and the dummy at rest.
        assert_eq!(
            floats("<PointData"),
            [1.5, -2.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]
        );
        assert_eq!(floats("<Points>")[..3], [0.1, 0.2, 0.0]);
        let p = pvd(&[(0.0, "f_0.vtu".into()), (0.5, "a&b.vtu".into())]);
        assert!(p.contains("timestep=\"0.5\""));
        assert!(p.contains("file=\"a&amp;b.vtu\""));
        assert_eq!(p.matches("<DataSet").count(), 2);
    }
}
