//! Triangle meshes from the interpolated 3D distance field (docs/method.md §5), and the `mesh`
//! stage's parameters.
//!
//! The 3D field φ(x, y, z) is the linear interpolation along z of the slices' 2D signed distance
//! fields ([`stack`]); its zero level is meshed with marching cubes ([`marching_cubes()`]) and
//! written as PLY ([`ply`]), OBJ ([`obj`]) or POV-Ray `mesh2` ([`pov`]) for the animator, as VTK
//! PolyData ([`vtp`]) for ParaView, and as a USD stage of the whole sequence ([`usd`]).

pub mod frames;
pub mod marching_cubes;
pub mod obj;
pub mod ply;
pub mod pov;
pub mod stack;
mod table;
pub mod through;
pub mod usd;
pub mod vtp;
pub mod warp;

pub use frames::{FrameSelection, spread};
pub use marching_cubes::marching_cubes;
pub use stack::{
    Blend, SliceStack, StackError, extract, extract_cubic, extract_dense, extract_through,
    extract_warped,
};
pub use through::Through;

use crate::params::Invalid;
use serde::{Deserialize, Serialize};

/// An indexed (welded) triangle mesh with per-vertex normals, counter-clockwise triangles seen
/// from outside the water. Coordinates: x travel, y up, z lateral.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Mesh {
    /// Vertex positions, 3 floats each.
    #[serde(with = "crate::codec::f32s")]
    pub positions: Vec<f32>,
    /// Unit outward normals, 3 floats per vertex.
    #[serde(with = "crate::codec::f32s")]
    pub normals: Vec<f32>,
    /// Triangle vertex indices, 3 per triangle.
    #[serde(with = "crate::codec::u32s")]
    pub indices: Vec<u32>,
}

impl Mesh {
    /// Number of vertices.
    pub fn vertex_count(&self) -> usize {
        self.positions.len() / 3
    }

    /// Number of triangles.
    pub fn triangle_count(&self) -> usize {
        self.indices.len() / 3
    }

    /// Volume enclosed by the triangles (divergence theorem, sum of signed tetrahedra from the
    /// origin, in f64): positive for a closed mesh whose triangles wind outward.
    pub fn signed_volume(&self) -> f64 {
        let p = |i: u32| {
            let i = 3 * i as usize;
            [0, 1, 2].map(|a| self.positions[i + a] as f64)
        };
        self.indices
            .chunks_exact(3)
            .map(|t| {
                let (a, b, c) = (p(t[0]), p(t[1]), p(t[2]));
                a[0] * (b[1] * c[2] - b[2] * c[1])
                    + a[1] * (b[2] * c[0] - b[0] * c[2])
                    + a[2] * (b[0] * c[1] - b[1] * c[0])
            })
            .sum::<f64>()
            / 6.0
    }

    /// True when the mesh is closed and consistently oriented: every directed edge (a, b) of a
    /// triangle occurs exactly once and its reverse (b, a) occurs exactly once, so every
    /// undirected edge lies in exactly two triangles that traverse it in opposite directions.
    /// Triangles with a repeated corner or an index past the vertex count make it false. The
    /// empty mesh is watertight.
    pub fn is_watertight(&self) -> bool {
        let nv = self.vertex_count() as u32;
        if !self.indices.len().is_multiple_of(3) || self.indices.iter().any(|&i| i >= nv) {
            return false;
        }
        let mut edges: Vec<(u32, u32)> = Vec::with_capacity(self.indices.len());
        for t in self.indices.chunks_exact(3) {
            if t[0] == t[1] || t[1] == t[2] || t[2] == t[0] {
                return false;
            }
            edges.extend([(t[0], t[1]), (t[1], t[2]), (t[2], t[0])]);
        }
        edges.sort_unstable();
        if edges.windows(2).any(|w| w[0] == w[1]) {
            return false;
        }
        edges
            .iter()
            .all(|&(a, b)| edges.binary_search(&(b, a)).is_ok())
    }

    /// blake3 of the mesh's positions, normals and indices (little-endian, each prefixed by
    /// its length): the same for the same mesh whatever file format shows it.
    pub fn digest(&self) -> [u8; 32] {
        // Words go through a buffer of 16 blake3 chunks: one hasher call per word would cost
        // more than the hashing, and wide updates let blake3 hash chunks side by side.
        fn words<T: Copy>(h: &mut blake3::Hasher, src: &[T], le: impl Fn(T) -> [u8; 4]) {
            h.update(&(src.len() as u64).to_le_bytes());
            let mut buf = vec![0u8; 16 * 1024];
            for part in src.chunks(buf.len() / 4) {
                for (d, &x) in buf.chunks_exact_mut(4).zip(part) {
                    d.copy_from_slice(&le(x));
                }
                h.update(&buf[..4 * part.len()]);
            }
        }
        let mut h = blake3::Hasher::new();
        words(&mut h, &self.positions, f32::to_le_bytes);
        words(&mut h, &self.normals, f32::to_le_bytes);
        words(&mut h, &self.indices, u32::to_le_bytes);
        *h.finalize().as_bytes()
    }

    /// Axis-aligned bounding box (min, max) of the vertices; `None` without vertices.
    pub fn bounds(&self) -> Option<([f32; 3], [f32; 3])> {
        let mut it = self.positions.chunks_exact(3);
        let first = it.next()?;
        let (mut lo, mut hi) = (
            [first[0], first[1], first[2]],
            [first[0], first[1], first[2]],
        );
        for p in it {
            for a in 0..3 {
                lo[a] = lo[a].min(p[a]);
                hi[a] = hi[a].max(p[a]);
            }
        }
        Some((lo, hi))
    }
}

/// How the field between two slices is made from theirs (docs/method.md §5).
///
/// TOML `"linear"` or `"warp"`. The canonical form (what node keys hash) names the warp's
/// code version, `"warp-v2"` today ([`warp::VERSION`]), so a change of the registration recomputes
/// warped meshes and leaves linear ones cached; that form is read back as well.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum Interpolation {
    /// The linear blend of the two distance fields in z (the default and the paper's).
    #[default]
    Linear,
    /// The two fields registered ([`warp::register`]) and each moved part of the way before
    /// blending ([`warp::blend`]).
    Warp,
}

impl Interpolation {
    fn is_linear(&self) -> bool {
        *self == Interpolation::Linear
    }
}

impl Serialize for Interpolation {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        match self {
            Interpolation::Linear => s.serialize_str("linear"),
            Interpolation::Warp => s.serialize_str(&format!("warp-v{}", warp::VERSION)),
        }
    }
}

impl<'de> Deserialize<'de> for Interpolation {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        let s = String::deserialize(d)?;
        match s.as_str() {
            "linear" => Ok(Interpolation::Linear),
            "warp" => Ok(Interpolation::Warp),
            v if v == format!("warp-v{}", warp::VERSION) => Ok(Interpolation::Warp),
            v => Err(serde::de::Error::custom(format!(
                "unknown interpolation `{v}`: use \"linear\" or \"warp\""
            ))),
        }
    }
}

/// The blend along z between slices ([`MeshParams::z_blend`]).
#[derive(Serialize, Deserialize, Clone, Copy, Debug, Default, PartialEq, Eq)]
#[serde(rename_all = "lowercase")]
pub enum ZBlend {
    /// Linear in z between two slices (TOML `"linear"`, the default).
    #[default]
    Linear,
    /// Monotone cubic Hermite through the neighbouring slices (TOML `"cubic"`).
    Cubic,
}

impl ZBlend {
    fn is_linear(&self) -> bool {
        *self == ZBlend::Linear
    }
}

/// File format of the meshes the `mesh` stage writes.
#[derive(Serialize, Deserialize, Clone, Copy, Debug, Default, PartialEq, Eq)]
#[serde(rename_all = "lowercase")]
pub enum MeshFormat {
    /// Binary little-endian PLY with normals (TOML `"ply"`, the default), see [`ply`].
    #[default]
    Ply,
    /// Wavefront OBJ text with normals (TOML `"obj"`), see [`obj`].
    Obj,
}

impl MeshFormat {
    /// File name extension, without the dot.
    pub fn extension(self) -> &'static str {
        match self {
            MeshFormat::Ply => "ply",
            MeshFormat::Obj => "obj",
        }
    }

    /// The file contents of `mesh` in this format, with `up` pointing up.
    pub fn encode(self, mesh: &Mesh, up: UpAxis) -> Vec<u8> {
        self.encode_turned(&up.apply(mesh), up)
    }

    /// The file contents of `turned`, a mesh already in `up`'s convention ([`UpAxis::apply`]),
    /// for a caller that writes it in other formats too and turns it once.
    pub fn encode_turned(self, turned: &Mesh, up: UpAxis) -> Vec<u8> {
        match self {
            MeshFormat::Ply => ply::write_binary(turned, up.axes()),
            MeshFormat::Obj => obj::write(turned, up.axes()).into_bytes(),
        }
    }
}

/// The axis that points up in the files the `mesh` stage writes. wavedb computes with y up (x
/// travel, z lateral), as ParaView, Houdini and USD's default expect; Blender's default is z
/// up.
#[derive(Serialize, Deserialize, Clone, Copy, Debug, Default, PartialEq, Eq)]
#[serde(rename_all = "lowercase")]
pub enum UpAxis {
    /// y up (TOML `"y"`, the default): the coordinates as computed.
    #[default]
    Y,
    /// z up (TOML `"z"`): turned a quarter about x, (x, y, z) → (x, −z, y), so water that
    /// rises along +y rises along +z and the frame stays right-handed.
    Z,
}

impl UpAxis {
    /// `mesh` in this axis convention: for z up, every position and normal turned a quarter
    /// about x (exact: a swap and a sign), triangles and their winding unchanged.
    pub fn apply<'a>(self, mesh: &'a Mesh) -> std::borrow::Cow<'a, Mesh> {
        match self {
            UpAxis::Y => std::borrow::Cow::Borrowed(mesh),
            UpAxis::Z => {
                // `+ 0.0` makes −0 (of a zero coordinate) +0, so files never print "-0".
                let turn = |v: &[f32]| -> Vec<f32> {
                    v.chunks_exact(3)
                        .flat_map(|p| [p[0], -p[2] + 0.0, p[1]])
                        .collect()
                };
                std::borrow::Cow::Owned(Mesh {
                    positions: turn(&mesh.positions),
                    normals: turn(&mesh.normals),
                    indices: mesh.indices.clone(),
                })
            }
        }
    }

    /// What the coordinates of a file in this convention are, for its header.
    pub fn axes(self) -> &'static str {
        match self {
            UpAxis::Y => "x travel, y up, z lateral",
            UpAxis::Z => "x travel, z up, y lateral reversed",
        }
    }

    /// True for the default, y up.
    pub fn is_y(&self) -> bool {
        *self == UpAxis::Y
    }

    /// The USD `upAxis` token.
    pub fn usd_token(self) -> &'static str {
        match self {
            UpAxis::Y => "Y",
            UpAxis::Z => "Z",
        }
    }
}

/// Largest accepted `z_cells`.
pub const MAX_Z_CELLS: usize = 256;

/// Parameters of the `mesh` stage (its TOML table). Every field is optional.
///
/// ```toml
/// # the mesh stage's parameter table
/// z_cells = 4          # cells along z between adjacent slices
/// interpolation = "linear"  # or "warp": register the two fields, move each part way
/// z_blend = "linear"   # or "cubic": C1 across the slices
/// through = "members"  # or "none": blend the two slices' fields alone (the paper's)
/// close = true         # outside the domain is air: closed, watertight pieces of water
/// format = "ply"       # or "obj"
/// frames = "0..120:4"  # or "all", or [0, 30, 60]
/// up_axis = "y"        # or "z": the axis that points up in every mesh file
/// vtk = true           # also frame_NNNN.vtp and meshes.pvd for ParaView
/// usd = true           # also water.usda, the sequence as one USD stage
/// povray = false       # also write POV-Ray mesh2 includes and a scene (and PNGs)
/// preview = 4          # frames kept for `render` and rendered by POV-Ray
/// povray_width = 640   # POV-Ray picture size in pixels
/// povray_height = 480
/// ```
#[derive(Serialize, Deserialize, Clone, Debug, PartialEq)]
#[serde(deny_unknown_fields, default)]
pub struct MeshParams {
    /// Cells along z between two adjacent slices, 1 ..= 256 (default 4). The field is linear in
    /// z between slices, so more cells only make the surface smoother where neighbouring slices
    /// differ.
    pub z_cells: usize,
    /// How the field between slices is made: `"linear"` (default, the paper's blend) or
    /// `"warp"` (registered, each slice moved part of the way; [`warp`]). Left out of the
    /// canonical form at its default.
    #[serde(skip_serializing_if = "Interpolation::is_linear")]
    pub interpolation: Interpolation,
    /// The blend along z between slices: `"linear"` (default; the field's slope in z jumps
    /// at every slice, a crease) or `"cubic"` (monotone cubic Hermite through the
    /// neighbouring slices, C1 across them: [`stack::cubic_planes`]; with `"warp"`, the
    /// warped blend along Hermite paths, C1 too: [`warp::blend_c1`]). Left out of the
    /// canonical form at its default.
    #[serde(skip_serializing_if = "ZBlend::is_linear")]
    pub z_blend: ZBlend,
    /// What the field between two slices passes through: `"members"` (default: the
    /// database members whose swept values lie between the two slices' members, each a slice
    /// of its own where its values lie, [`through`]) or `"none"` (the two slices' fields
    /// are blended, the paper's). `"none"` is left out of the canonical form, so a node that
    /// asks for it keeps the key it had before the parameter existed.
    #[serde(skip_serializing_if = "Through::is_none")]
    pub through: Through,
    /// Default true: everything outside the domain (beyond the grid and beyond the outer slices)
    /// counts as air, so every piece of water is closed and watertight; the cap lies within one
    /// cell outside the domain. False leaves the surface open where it meets the domain boundary.
    pub close: bool,
    /// Mesh file format: `"ply"` (default, binary little-endian) or `"obj"`.
    pub format: MeshFormat,
    /// Output frames to mesh: `"all"` (default), `"start..end:step"` (end exclusive, e.g.
    /// `"0..120:4"`), or a list of frame indices such as `[0, 30, 60]`.
    pub frames: FrameSelection,
    /// The axis that points up in the mesh files (PLY or OBJ, VTK, USD): `"y"` (default, as
    /// computed) or `"z"` (Blender's convention), see [`UpAxis`]. The POV-Ray files and the
    /// previews keep y up, POV-Ray's own convention. Left out of the canonical form at its
    /// default, so nodes keep the keys they had before the parameter existed.
    #[serde(skip_serializing_if = "UpAxis::is_y")]
    pub up_axis: UpAxis,
    /// Default true: also write each frame as VTK PolyData (`frame_NNNN.vtp`) and the ParaView
    /// collection `meshes.pvd` of them. Left out of the canonical form at its default.
    #[serde(skip_serializing_if = "is_true")]
    pub vtk: bool,
    /// Default true: also write the USD stage `water.usda` of the sequence, with its per-frame
    /// layers under `usd/`. Left out of the canonical form at its default.
    #[serde(skip_serializing_if = "is_true")]
    pub usd: bool,
    /// Default false: also write a POV-Ray `mesh2` include per frame and a scene file, and
    /// render the preview frames to PNG when the `povray` program is installed.
    pub povray: bool,
    /// How many of the meshed frames, evenly spaced (first and last included), are previews
    /// (default 4, at most 64): their meshes are kept in the stage's output for `render`, and
    /// they are the frames POV-Ray renders. 0 keeps none.
    pub preview: usize,
    /// Width of the POV-Ray pictures in pixels (default 640).
    pub povray_width: u32,
    /// Height of the POV-Ray pictures in pixels (default 480).
    pub povray_height: u32,
}

fn is_true(b: &bool) -> bool {
    *b
}

/// Largest accepted `preview`.
pub const MAX_PREVIEW: usize = 64;

impl Default for MeshParams {
    fn default() -> Self {
        MeshParams {
            z_cells: 4,
            interpolation: Interpolation::Linear,
            z_blend: ZBlend::Linear,
            through: Through::Members,
            close: true,
            format: MeshFormat::Ply,
            frames: FrameSelection::All,
            up_axis: UpAxis::Y,
            vtk: true,
            usd: true,
            povray: false,
            preview: 4,
            povray_width: 640,
            povray_height: 480,
        }
    }
}

impl MeshParams {
    /// Checks ranges (frame indices against the frame count are checked by
    /// [`FrameSelection::indices`]).
    pub fn validate(&self) -> Result<(), Invalid> {
        if !(1..=MAX_Z_CELLS).contains(&self.z_cells) {
            return Err(Invalid::new(
                "z_cells",
                format!(
                    "must be an integer in [1, {MAX_Z_CELLS}], got {}",
                    self.z_cells
                ),
            ));
        }
        if self.preview > MAX_PREVIEW {
            return Err(Invalid::new(
                "preview",
                format!(
                    "must be an integer in [0, {MAX_PREVIEW}], got {}",
                    self.preview
                ),
            ));
        }
        for (key, v) in [
            ("povray_width", self.povray_width),
            ("povray_height", self.povray_height),
        ] {
            if !(16..=8192).contains(&v) {
                return Err(Invalid::new(
                    key,
                    format!("must be a pixel count in [16, 8192], got {v}"),
                ));
            }
        }
        self.frames.check()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A unit cube [0, 1]³ of 12 outward triangles.
    fn cube() -> Mesh {
        let positions: Vec<f32> = (0..8)
            .flat_map(|c| [c & 1, (c >> 1) & 1, (c >> 2) & 1].map(|x| x as f32))
            .collect();
        #[rustfmt::skip]
        let indices = vec![
            0, 2, 1, 1, 2, 3, // z = 0
            4, 5, 6, 5, 7, 6, // z = 1
            0, 1, 4, 1, 5, 4, // y = 0
            2, 6, 3, 3, 6, 7, // y = 1
            0, 4, 2, 2, 4, 6, // x = 0
            1, 3, 5, 3, 7, 5, // x = 1
        ];
        Mesh {
            normals: vec![0.0; positions.len()],
            positions,
            indices,
        }
    }

    #[test]
    fn digest_tells_meshes_apart() {
        let m = cube();
        assert_eq!(m.digest(), m.clone().digest());
        let mut n = m.clone();
        n.normals[5] = 1.0;
        assert_ne!(n.digest(), m.digest());
        let mut n = m.clone();
        n.indices.swap(0, 1);
        assert_ne!(n.digest(), m.digest());
        // The length prefixes keep a word from moving between the arrays unnoticed.
        let a = Mesh {
            positions: vec![1.0, 2.0, 3.0],
            normals: vec![],
            indices: vec![],
        };
        let b = Mesh {
            positions: vec![],
            normals: vec![1.0, 2.0, 3.0],
            indices: vec![],
        };
        assert_ne!(a.digest(), b.digest());
        // Longer than one hashing buffer (4096 words).
        let big = Mesh {
            positions: (0..30_000).map(|i| i as f32).collect(),
            normals: vec![],
            indices: vec![],
        };
        let mut other = big.clone();
        other.positions[29_999] = 0.5;
        assert_ne!(big.digest(), other.digest());
    }

    #[test]
    fn volume_watertightness_and_bounds() {
        let m = cube();
        assert!(m.is_watertight());
        assert!((m.signed_volume() - 1.0).abs() < 1e-12);
        assert_eq!(m.bounds(), Some(([0.0; 3], [1.0; 3])));
        // One triangle flipped: closed but inconsistently oriented.
        let mut flipped = m.clone();
        flipped.indices.swap(0, 1);
        assert!(!flipped.is_watertight());
        // One triangle missing: open.
        let mut open = m.clone();
        open.indices.truncate(33);
        assert!(!open.is_watertight());
        // A triangle doubled: edges in four triangles.
        let mut doubled = m.clone();
        doubled.indices.extend_from_slice(&[0, 2, 1, 0, 1, 2]);
        assert!(!doubled.is_watertight());
        // Degenerate or out-of-range corners.
        let mut bad = m.clone();
        bad.indices[2] = 0;
        assert!(!bad.is_watertight());
        bad.indices[2] = 99;
        assert!(!bad.is_watertight());
        // Inside-out: negative volume.
        let mut inverted = m.clone();
        for t in inverted.indices.chunks_exact_mut(3) {
            t.swap(1, 2);
        }
        assert!(inverted.is_watertight() && (inverted.signed_volume() + 1.0).abs() < 1e-12);
        assert_eq!(Mesh::default().bounds(), None);
        assert!(Mesh::default().is_watertight());
    }

    #[test]
    fn params_toml_defaults_and_validation() {
        let p: MeshParams = toml::from_str("").unwrap();
        assert_eq!(p, MeshParams::default());
        assert_eq!(
            (p.z_cells, p.close, p.format, p.povray),
            (4, true, MeshFormat::Ply, false)
        );
        assert_eq!(p.frames, FrameSelection::All);
        p.validate().unwrap();
        let p: MeshParams = toml::from_str(
            "z_cells = 8\nclose = false\nformat = \"obj\"\nframes = [0, 30]\npovray = true",
        )
        .unwrap();
        assert_eq!(p.format.extension(), "obj");
        assert_eq!(p.frames.indices(31).unwrap(), vec![0, 30]);
        let back: MeshParams = toml::from_str(&toml::to_string(&p).unwrap()).unwrap();
        assert_eq!(back, p);
        // The example in the doc of `MeshParams`.
        let doc: MeshParams = toml::from_str(
            "z_cells = 4\nclose = true\nformat = \"ply\"\nframes = \"0..120:4\"\npovray = false",
        )
        .unwrap();
        doc.validate().unwrap();
        assert_eq!(doc.frames.indices(120).unwrap().len(), 30);
        assert!(toml::from_str::<MeshParams>("zcells = 3").is_err());
        assert!(toml::from_str::<MeshParams>("format = \"stl\"").is_err());
        for (text, path) in [("z_cells = 0", "z_cells"), ("frames = []", "frames")] {
            let p: MeshParams = toml::from_str(text).unwrap();
            assert_eq!(p.validate().unwrap_err().path, path);
        }
        let e = MeshParams {
            frames: FrameSelection::parse("0..200").unwrap(),
            ..MeshParams::default()
        }
        .frames
        .indices(120)
        .unwrap_err();
        assert_eq!(e.path, "frames");
    }

    #[test]
    fn format_encodes() {
        let m = cube();
        assert_eq!(
            ply::read(&MeshFormat::Ply.encode(&m, UpAxis::Y)).unwrap(),
            m
        );
        let obj = String::from_utf8(MeshFormat::Obj.encode(&m, UpAxis::Y)).unwrap();
        assert_eq!(obj.lines().filter(|l| l.starts_with("f ")).count(), 12);
    }
}
