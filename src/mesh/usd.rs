//! The mesh sequence as one USD stage (`water.usda`), which Blender (Mesh Sequence Cache or
//! USD import), Houdini (Solaris, or a USD import SOP) and USD's own tools open as one
//! animated mesh of varying topology.
//!
//! Each frame is its own small layer (`usd/frame_NNNN.usda`), written as soon as the frame is
//! meshed, and the stage pulls them in as USD *value clips*: the prim `/water/surface` holds
//! one clip per frame, active from that frame's time code on, so its `points`, `normals`,
//! `faceVertexCounts`, `faceVertexIndices` and `extent` have one time sample per frame. That
//! keeps memory bounded by a few frames, where one layer with every sample would be assembled
//! whole. Time codes are the simulation's frame numbers, at `timeCodesPerSecond` frames a
//! second; positions are in metres (`metersPerUnit = 1`). The tank is a second prim,
//! `/water/tank`, a box of guide purpose: viewports show it on request, renders leave it out.

use std::fmt::Write as _;

use super::{Mesh, UpAxis};

/// The prim that holds the water surface.
pub const SURFACE: &str = "/water/surface";

/// The attributes whose values come from the clips: the manifest declares them.
const CLIP_ATTRIBUTES: &[(&str, &str)] = &[
    ("point3f[]", "points"),
    ("normal3f[]", "normals"),
    ("int[]", "faceVertexCounts"),
    ("int[]", "faceVertexIndices"),
    ("float3[]", "extent"),
];

/// Writes `v` as USD tuples `(x, y, z), …`, each number in its shortest round-trip form.
/// Through `zmij` and `itoa` rather than `format!`: the text of a sequence is millions of
/// numbers, and std's formatting took most of a re-edit's time.
fn tuples(s: &mut String, v: &[f32]) {
    let mut buf = zmij::Buffer::new();
    for (k, p) in v.chunks_exact(3).enumerate() {
        s.push_str(if k == 0 { "(" } else { ", (" });
        for (a, &x) in p.iter().enumerate() {
            if a > 0 {
                s.push_str(", ");
            }
            s.push_str(buf.format(x));
        }
        s.push(')');
    }
}

/// Writes `v` as a USD list body `a, b, …`.
fn ints(s: &mut String, v: impl Iterator<Item = u32>) {
    let mut buf = itoa::Buffer::new();
    for (k, i) in v.enumerate() {
        if k > 0 {
            s.push_str(", ");
        }
        s.push_str(buf.format(i));
    }
}

/// A time code as text: integral codes without a fraction.
fn code(t: f64) -> String {
    if t.fract() == 0.0 && t.abs() < 1e15 {
        format!("{}", t as i64)
    } else {
        format!("{t}")
    }
}

/// The clip layer of one frame: `mesh` (already in the file's axis convention) as the
/// surface's samples at time code `time`.
pub fn clip(mesh: &Mesh, time: f64) -> String {
    let t = code(time);
    let mut s = String::with_capacity(64 * mesh.vertex_count() + 16 * mesh.indices.len() + 512);
    s.push_str("#usda 1.0\n\nover \"water\"\n{\n    over \"surface\"\n    {\n");
    let _ = write!(
        s,
        "        point3f[] points.timeSamples = {{\n            {t}: ["
    );
    tuples(&mut s, &mesh.positions);
    let _ = write!(
        s,
        "],\n        }}\n        normal3f[] normals.timeSamples = {{\n            {t}: ["
    );
    tuples(&mut s, &mesh.normals);
    let _ = write!(
        s,
        "],\n        }}\n        int[] faceVertexCounts.timeSamples = {{\n            {t}: ["
    );
    ints(&mut s, std::iter::repeat_n(3, mesh.triangle_count()));
    let _ = write!(
        s,
        "],\n        }}\n        int[] faceVertexIndices.timeSamples = {{\n            {t}: ["
    );
    ints(&mut s, mesh.indices.iter().copied());
    let _ = write!(
        s,
        "],\n        }}\n        float3[] extent.timeSamples = {{\n            {t}: ["
    );
    let (lo, hi) = mesh.bounds().unwrap_or(([0.0; 3], [0.0; 3]));
    tuples(&mut s, &[lo, hi].concat());
    s.push_str("],\n        }\n    }\n}\n");
    s
}

/// The clips' manifest: the attributes they give values to.
pub fn manifest() -> String {
    let mut s = String::from("#usda 1.0\n\nover \"water\"\n{\n    over \"surface\"\n    {\n");
    for (ty, name) in CLIP_ATTRIBUTES {
        let _ = writeln!(s, "        {ty} {name}");
    }
    s.push_str("    }\n}\n");
    s
}

/// What the stage file says besides its clips.
pub struct Stage<'a> {
    /// The frames: time code and the clip layer's path relative to the stage file, in order
    /// of time.
    pub clips: &'a [(f64, String)],
    /// The manifest's path relative to the stage file.
    pub manifest: &'a str,
    /// Time codes a second (the simulation's frame rate).
    pub codes_per_second: f64,
    /// The files' up axis (the clips' meshes are already turned to it).
    pub up: UpAxis,
    /// The tank's box (min, max) in the computed convention (y up), before turning.
    pub tank: ([f32; 3], [f32; 3]),
    /// A line saying what the stage is.
    pub doc: &'a str,
}

/// The stage file.
pub fn stage(st: &Stage) -> String {
    let esc = |v: &str| v.replace('\\', "\\\\").replace('"', "\\\"");
    let first = st.clips.first().map_or(0.0, |c| c.0);
    let last = st.clips.last().map_or(0.0, |c| c.0);
    let fps = st.codes_per_second;
    let mut s = String::from("#usda 1.0\n(\n    defaultPrim = \"water\"\n");
    let _ = writeln!(s, "    doc = \"{}\"", esc(st.doc));
    let _ = writeln!(s, "    endTimeCode = {}", code(last));
    let _ = writeln!(s, "    framesPerSecond = {fps}");
    s.push_str("    metersPerUnit = 1\n");
    let _ = writeln!(s, "    startTimeCode = {}", code(first));
    let _ = writeln!(s, "    timeCodesPerSecond = {fps}");
    let _ = writeln!(s, "    upAxis = \"{}\"\n)\n", st.up.usd_token());
    s.push_str("def Xform \"water\" (\n    kind = \"component\"\n)\n{\n");
    s.push_str(
        "    def Mesh \"surface\" (\n        clips = {\n            dictionary default = {\n",
    );
    let pairs = |s: &mut String, f: &dyn Fn(usize, f64) -> String| {
        for (k, (t, _)) in st.clips.iter().enumerate() {
            let sep = if k == 0 { "" } else { ", " };
            let _ = write!(s, "{sep}{}", f(k, *t));
        }
    };
    s.push_str("                double2[] active = [");
    pairs(&mut s, &|k, t| format!("({}, {k})", code(t)));
    s.push_str("]\n                asset[] assetPaths = [");
    pairs(&mut s, &|k, _| format!("@{}@", st.clips[k].1));
    let _ = write!(
        s,
        "]\n                asset manifestAssetPath = @{}@\n                string primPath = \"{SURFACE}\"\n",
        st.manifest
    );
    s.push_str("                double2[] times = [");
    pairs(&mut s, &|_, t| format!("({0}, {0})", code(t)));
    s.push_str("]\n            }\n        }\n    )\n    {\n");
    s.push_str(
        "        uniform bool doubleSided = false\n\
         \x20       normal3f[] normals (\n            interpolation = \"vertex\"\n        )\n\
         \x20       uniform token orientation = \"rightHanded\"\n\
         \x20       color3f[] primvars:displayColor = [(0.25, 0.5, 0.85)]\n\
         \x20       uniform token subdivisionScheme = \"none\"\n    }\n\n",
    );
    // The tank: a box whose faces wind outward, of guide purpose.
    let box_mesh = tank_box(st.tank);
    let tank = st.up.apply(&box_mesh);
    s.push_str("    def Mesh \"tank\"\n    {\n        float3[] extent = [");
    let (lo, hi) = tank.bounds().unwrap_or(([0.0; 3], [0.0; 3]));
    tuples(&mut s, &[lo, hi].concat());
    s.push_str("]\n        int[] faceVertexCounts = [4, 4, 4, 4, 4, 4]\n        int[] faceVertexIndices = [");
    ints(&mut s, tank.indices.iter().copied());
    s.push_str("]\n        point3f[] points = [");
    tuples(&mut s, &tank.positions);
    s.push_str(
        "]\n        color3f[] primvars:displayColor = [(0.6, 0.6, 0.6)]\n\
         \x20       float[] primvars:displayOpacity = [0.2]\n\
         \x20       uniform token purpose = \"guide\"\n\
         \x20       uniform token subdivisionScheme = \"none\"\n    }\n}\n",
    );
    s
}

/// The box `(lo, hi)` as 8 corners and 6 quads wound counter-clockwise seen from outside (the
/// quads' corners in `indices`, four each).
fn tank_box((lo, hi): ([f32; 3], [f32; 3])) -> Mesh {
    let mut positions = Vec::with_capacity(24);
    for k in 0..8 {
        positions.extend([
            if k & 1 == 0 { lo[0] } else { hi[0] },
            if k & 2 == 0 { lo[1] } else { hi[1] },
            if k & 4 == 0 { lo[2] } else { hi[2] },
        ]);
    }
    Mesh {
        positions,
        normals: Vec::new(),
        indices: vec![
            0, 4, 6, 2, // x = lo
            1, 3, 7, 5, // x = hi
            0, 1, 5, 4, // y = lo
            2, 6, 7, 3, // y = hi
            0, 2, 3, 1, // z = lo
            4, 5, 7, 6, // z = hi
        ],
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn tri() -> Mesh {
        Mesh {
            positions: vec![0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.5, 0.0],
            normals: [0.0f32, 0.0, 1.0].repeat(3),
            indices: vec![0, 1, 2],
        }
    }

    #[test]
    fn a_clip_holds_one_sample_of_each_clip_attribute() {
        let c = clip(&tri(), 7.0);
        for (ty, name) in CLIP_ATTRIBUTES {
            assert!(
                c.contains(&format!("{ty} {name}.timeSamples = {{\n            7: [")),
                "{name}: {c}"
            );
        }
        assert!(c.contains(
            "points.timeSamples = {\n            7: [(0.0, 0.0, 0.0), (1.0, 0.0, 0.0), (0.0, 0.5, 0.0)]"
        ));
        assert!(c.contains("faceVertexIndices.timeSamples = {\n            7: [0, 1, 2]"));
        assert!(
            c.contains("extent.timeSamples = {\n            7: [(0.0, 0.0, 0.0), (1.0, 0.5, 0.0)]")
        );
        assert_eq!(code(0.5), "0.5");
    }

    #[test]
    fn the_stage_activates_each_clip_at_its_frame() {
        let clips = vec![
            (0.0, "usd/frame_0000.usda".to_string()),
            (4.0, "usd/frame_0004.usda".into()),
        ];
        let s = stage(&Stage {
            clips: &clips,
            manifest: "usd/manifest.usda",
            codes_per_second: 40.0,
            up: UpAxis::Z,
            tank: ([0.0, 0.0, 0.0], [0.6, 0.3, 0.2]),
            doc: "wavedb \"quick\"",
        });
        assert!(s.contains("double2[] active = [(0, 0), (4, 1)]"), "{s}");
        assert!(s.contains("double2[] times = [(0, 0), (4, 4)]"), "{s}");
        assert!(s.contains("asset[] assetPaths = [@usd/frame_0000.usda@, @usd/frame_0004.usda@]"));
        assert!(s.contains("upAxis = \"Z\""));
        assert!(s.contains("startTimeCode = 0\n") && s.contains("endTimeCode = 4\n"));
        assert!(s.contains("doc = \"wavedb \\\"quick\\\"\""));
        // z up: the tank's height (y, 0.3) is along z, its width (z, 0.2) along −y.
        assert!(
            s.contains("float3[] extent = [(0.0, -0.2, 0.0), (0.6, 0.0, 0.3)]"),
            "{s}"
        );
    }

    #[test]
    fn the_tank_box_winds_outward() {
        let b = tank_box(([0.0; 3], [1.0, 2.0, 3.0]));
        // Split into triangles, the closed box encloses its volume with a positive sign.
        let tris: Vec<u32> = b
            .indices
            .chunks_exact(4)
            .flat_map(|q| [q[0], q[1], q[2], q[0], q[2], q[3]])
            .collect();
        let m = Mesh { indices: tris, ..b };
        assert!(m.is_watertight());
        assert!(
            (m.signed_volume() - 6.0).abs() < 1e-9,
            "{}",
            m.signed_volume()
        );
    }
}
