//! POV-Ray output: `mesh2` include files and a scene that renders them (the paper rendered its
//! results with POV-Ray, docs/method.md §5).
//!
//! POV-Ray's frame is left-handed (x right, y up, z away from the viewer) while wavedb's is
//! right-handed (x travel, y up, z lateral). Everything written here maps wavedb's (x, y, z) to
//! POV-Ray's (x, y, −z), so renders are not mirrored; triangle corners are swapped to keep them
//! counter-clockwise seen from the air. Camera parameters are given in wavedb coordinates.

use super::Mesh;
use std::fmt::Write;

/// Turns `name` into a POV-Ray identifier: letters, digits and `_`, not starting with a digit.
pub fn identifier(name: &str) -> String {
    let mut s: String = name
        .chars()
        .map(|c| if c.is_ascii_alphanumeric() { c } else { '_' })
        .collect();
    if s.is_empty() || s.starts_with(|c: char| c.is_ascii_digit()) {
        s.insert(0, '_');
    }
    s
}

/// `#declare NAME = mesh2 { … }` with vertex and normal vectors and faces, for `#include`.
///
/// `name` is made a valid identifier with [`identifier`]. A watertight mesh also gets an
/// `inside_vector`, so POV-Ray treats it as a solid (needed for refraction and media).
pub fn mesh2(mesh: &Mesh, name: &str) -> String {
    let (nv, nf) = (mesh.vertex_count(), mesh.triangle_count());
    let mut s = String::with_capacity(nv * 70 + nf * 25 + 200);
    let _ = writeln!(
        s,
        "// wavedb water surface: {nv} vertices, {nf} triangles\n#declare {} = mesh2 {{",
        identifier(name)
    );
    let vectors = |s: &mut String, what: &str, v: &[f32]| {
        let _ = write!(s, "  {what} {{\n    {}", v.len() / 3);
        for p in v.chunks_exact(3) {
            let _ = write!(s, ",\n    <{}, {}, {}>", p[0], p[1], -p[2]);
        }
        let _ = writeln!(s, "\n  }}");
    };
    vectors(&mut s, "vertex_vectors", &mesh.positions);
    if mesh.normals.len() == mesh.positions.len() && nv > 0 {
        vectors(&mut s, "normal_vectors", &mesh.normals);
    }
    let _ = write!(s, "  face_indices {{\n    {nf}");
    for t in mesh.indices.chunks_exact(3) {
        let _ = write!(s, ",\n    <{}, {}, {}>", t[0], t[2], t[1]);
    }
    let _ = writeln!(s, "\n  }}");
    if nf > 0 && mesh.is_watertight() {
        let _ = writeln!(s, "  inside_vector <0, 0, 1>");
    }
    let _ = writeln!(s, "}}");
    s
}

/// Camera, light and floor of the scene written by [`scene`] (wavedb coordinates, metres).
#[derive(Clone, Debug, PartialEq)]
pub struct PovScene {
    /// Identifier every include declares its mesh under (pass the same to [`mesh2`]).
    pub object: String,
    /// Camera position.
    pub camera: [f64; 3],
    /// Point the camera looks at.
    pub look_at: [f64; 3],
    /// Horizontal field of view, degrees.
    pub angle: f64,
    /// Position of the white point light.
    pub light: [f64; 3],
    /// Height y of a checkered floor plane; `None` for no floor.
    pub floor: Option<f64>,
}

/// Identifier [`PovScene::default`] and [`PovScene::framing`] use for the water mesh.
pub const WATER: &str = "WavedbWater";

impl Default for PovScene {
    /// A view of the unit cube from the front right, above.
    fn default() -> Self {
        PovScene::framing([0.0; 3], [1.0; 3])
    }
}

impl PovScene {
    /// A view that frames the box `min..max` (e.g. [`Mesh::bounds`] of the first frame):
    /// from above, ahead of the wave and to the +z side, looking at the middle of the box's
    /// lower third (where the water is), with the floor at the box's bottom.
    pub fn framing(min: [f32; 3], max: [f32; 3]) -> Self {
        let c = [0, 1, 2].map(|a| 0.5 * (min[a] as f64 + max[a] as f64));
        let d = (0..3)
            .map(|a| (max[a] as f64 - min[a] as f64).powi(2))
            .sum::<f64>()
            .sqrt()
            .max(1e-3);
        // Water sits at the bottom of the box (the tank is taller than the water): aim at the
        // lower third, so the water fills the middle of the picture rather than its foot.
        let look = [
            c[0],
            min[1] as f64 + 0.3 * (max[1] as f64 - min[1] as f64),
            c[2],
        ];
        PovScene {
            object: WATER.to_string(),
            camera: [look[0] + 0.35 * d, look[1] + 0.4 * d, look[2] + 1.1 * d],
            look_at: look,
            angle: 45.0,
            light: [c[0] - d, c[1] + 3.0 * d, c[2] + 2.0 * d],
            floor: Some(min[1] as f64 - 1e-3 * d),
        }
    }
}

fn vector(v: [f64; 3]) -> String {
    format!("<{}, {}, {}>", v[0], v[1], -v[2])
}

fn quoted(s: &str) -> String {
    let mut q = String::with_capacity(s.len() + 2);
    q.push('"');
    for c in s.chars() {
        if c == '"' || c == '\\' {
            q.push('\\');
        }
        q.push(c);
    }
    q.push('"');
    q
}

/// A POV-Ray scene that renders the water from `includes` (file names of [`mesh2`] includes,
/// each declaring [`PovScene::object`]).
///
/// With several includes, frame f of an animation render shows `includes[f]`: render all with
/// `povray scene.pov +KFI0 +KFF<n-1>` (a still render shows the first). The water is a clear
/// refracting material (ior 1.33) under a point light and a sky-coloured background.
pub fn scene(includes: &[String], view: &PovScene) -> String {
    let name = identifier(&view.object);
    let mut s = String::new();
    let _ = writeln!(
        s,
        "// wavedb scene: {} frame(s) of water\n#version 3.7;\nglobal_settings {{ assumed_gamma 1.0 }}\n",
        includes.len()
    );
    match includes {
        [] => {
            let _ = writeln!(s, "// no frames: nothing to show\n");
        }
        [one] => {
            let _ = writeln!(s, "#include {}\n", quoted(one));
        }
        many => {
            let _ = writeln!(s, "#declare WavedbFrames = array[{}] {{", many.len());
            let list: Vec<String> = many.iter().map(|f| format!("  {}", quoted(f))).collect();
            let _ = writeln!(s, "{}\n}}", list.join(",\n"));
            let _ = writeln!(
                s,
                "#include WavedbFrames[min(max(frame_number, 0), {})]\n",
                many.len() - 1
            );
        }
    }
    let _ = writeln!(
        s,
        "camera {{\n  location {}\n  look_at {}\n  angle {}\n  right x * image_width / image_height\n}}\n",
        vector(view.camera),
        vector(view.look_at),
        view.angle
    );
    let _ = writeln!(
        s,
        "light_source {{ {} color rgb <1, 1, 1> }}\nbackground {{ rgb <0.72, 0.82, 0.93> }}\n",
        vector(view.light)
    );
    if let Some(y) = view.floor {
        let _ = writeln!(
            s,
            "plane {{ y, {y}\n  pigment {{ checker rgb <0.85, 0.85, 0.8> rgb <0.55, 0.6, 0.65> scale 0.1 }}\n  finish {{ diffuse 0.8 }}\n}}\n"
        );
    }
    if !includes.is_empty() {
        let _ = writeln!(
            s,
            "object {{ {name}\n  material {{\n    texture {{\n      pigment {{ rgbf <0.75, 0.9, 1.0, 0.9> }}\n      \
             finish {{ diffuse 0.05 specular 0.8 roughness 0.002 reflection {{ 0.03, 1.0 fresnel on }} conserve_energy }}\n    }}\n    \
             interior {{ ior 1.33 }}\n  }}\n}}"
        );
    }
    s
}

/// Command-line arguments of a headless POV-Ray render of `scene` (a file in the working
/// directory) to PNG on standard output: `+W`/`+H` the picture size, `+A0.3` antialiasing
/// (POV-Ray's default threshold) with jitter off (`-J`, so samples do not depend on a random
/// sequence), `-D` no display window, `-V` no verbose progress, `-P` no pause, `+FN` PNG and
/// `+O-` the picture on standard output (POV-Ray writes no file of its own).
pub fn render_args(scene: &str, width: u32, height: u32) -> Vec<String> {
    vec![
        format!("+I{scene}"),
        "+O-".into(),
        "+FN".into(),
        format!("+W{width}"),
        format!("+H{height}"),
        "+A0.3".into(),
        "-J".into(),
        "-D".into(),
        "-V".into(),
        "-P".into(),
    ]
}

/// `png` without its ancillary text and time chunks (`tIME`, `tEXt`, `zTXt`, `iTXt`): POV-Ray
/// stamps the render date there, so two renders of one scene would differ only in them.
/// Bytes that are not a PNG chunk stream come back unchanged.
pub fn strip_png_metadata(png: &[u8]) -> Vec<u8> {
    const SIGNATURE: &[u8] = b"\x89PNG\r\n\x1a\n";
    if !png.starts_with(SIGNATURE) {
        return png.to_vec();
    }
    let mut out = SIGNATURE.to_vec();
    let mut at = SIGNATURE.len();
    while at + 12 <= png.len() {
        let len = u32::from_be_bytes([png[at], png[at + 1], png[at + 2], png[at + 3]]) as usize;
        let Some(end) = (at + 12).checked_add(len).filter(|&e| e <= png.len()) else {
            return png.to_vec();
        };
        let kind = &png[at + 4..at + 8];
        if !matches!(kind, b"tIME" | b"tEXt" | b"zTXt" | b"iTXt") {
            out.extend_from_slice(&png[at..end]);
        }
        at = end;
    }
    if at != png.len() {
        return png.to_vec();
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    fn tetra() -> Mesh {
        // A closed tetrahedron, outward counter-clockwise.
        Mesh {
            positions: vec![0., 0., 0., 1., 0., 0., 0., 1., 0., 0., 0., 1.],
            normals: vec![-1., -1., -1., 1., 0., 0., 0., 1., 0., 0., 0., 1.],
            indices: vec![0, 2, 1, 0, 1, 3, 0, 3, 2, 1, 2, 3],
        }
    }

    #[test]
    fn mesh2_counts_mirror_and_solid() {
        let m = tetra();
        assert!(m.is_watertight());
        let text = mesh2(&m, "frame 7");
        assert!(text.contains("#declare frame_7 = mesh2 {"), "{text}");
        assert!(text.contains("vertex_vectors {\n    4,"));
        assert!(text.contains("normal_vectors {\n    4,"));
        assert!(text.contains("face_indices {\n    4,"));
        // z mirrored, faces swapped.
        assert!(text.contains("<0, 0, -1>"));
        assert!(text.contains("<0, 1, 2>"));
        assert!(text.contains("inside_vector"));
        let open = Mesh {
            indices: m.indices[..9].to_vec(),
            ..m
        };
        assert!(!mesh2(&open, "x").contains("inside_vector"));
        let braces = |t: &str| t.matches('{').count() == t.matches('}').count();
        assert!(braces(&text));
    }

    #[test]
    fn render_command_is_headless_and_sized() {
        let args = render_args("scene.pov", 320, 240);
        for want in [
            "+Iscene.pov",
            "+O-",
            "+FN",
            "+W320",
            "+H240",
            "+A0.3",
            "-J",
            "-D",
        ] {
            assert!(
                args.iter().any(|a| a == want),
                "{want} missing from {args:?}"
            );
        }
    }

    #[test]
    fn png_metadata_is_stripped() {
        let chunk = |kind: &[u8], body: &[u8]| {
            let mut c = (body.len() as u32).to_be_bytes().to_vec();
            c.extend_from_slice(kind);
            c.extend_from_slice(body);
            c.extend_from_slice(&[0, 0, 0, 0]); // CRC: not checked here
            c
        };
        let sig = b"\x89PNG\r\n\x1a\n".to_vec();
        let ihdr = chunk(b"IHDR", &[0; 13]);
        let idat = chunk(b"IDAT", &[1, 2, 3]);
        let iend = chunk(b"IEND", &[]);
        let with = [
            sig.clone(),
            ihdr.clone(),
            chunk(b"tIME", &[7; 7]),
            chunk(b"tEXt", b"Comment\0Render Date: today"),
            idat.clone(),
            iend.clone(),
        ]
        .concat();
        let without = [sig, ihdr, idat, iend].concat();
        assert_eq!(strip_png_metadata(&with), without);
        assert_eq!(strip_png_metadata(&without), without);
        // Not a PNG, or a truncated one: unchanged.
        assert_eq!(strip_png_metadata(b"nope"), b"nope");
        assert_eq!(
            strip_png_metadata(&with[..with.len() - 3]),
            &with[..with.len() - 3]
        );
    }

    #[test]
    fn scene_lists_includes() {
        let view = PovScene::framing([0.0, 0.0, -0.5], [1.6, 0.6, 0.5]);
        // The middle of the lower third: x and z centred, y at 0.3 of the height.
        assert_eq!(view.look_at, [0.8f32 as f64, 0.3 * 0.6f32 as f64, 0.0]);
        let one = scene(&["water_0000.inc".into()], &view);
        assert!(one.contains("#include \"water_0000.inc\""));
        assert!(one.contains("object { WavedbWater"));
        let names: Vec<String> = (0..3).map(|i| format!("w\"{i}.inc")).collect();
        let many = scene(&names, &view);
        assert!(many.contains("array[3]") && many.contains("\"w\\\"2.inc\""));
        assert!(many.contains("min(max(frame_number, 0), 2)"));
        for t in [&one, &many, &scene(&[], &view)] {
            assert_eq!(t.matches('{').count(), t.matches('}').count());
        }
    }
}
