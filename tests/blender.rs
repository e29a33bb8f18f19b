//! The meshes imported into Blender (its `bpy` module, `tests/blender_read.py`) as the README's
//! "Opening the results" says: the USD stage as one animated object, and PLY frames with the
//! import axes given there, each checked against the PLY files (counts, and up staying up).
//!
//! Ignored by default: it needs a Python with the `bpy` package (PyPI). `.ci/run` installs one
//! and runs it; by hand:
//!
//! ```text
//! python3 -m venv target/vtk-venv && target/vtk-venv/bin/pip install bpy
//! WAVEDB_BLENDER_PYTHON=target/vtk-venv/bin/python cargo test --test blender -- --ignored
//! ```

mod common;

use common::{Env, TINY};
use wavedb::mesh::{Mesh, ply};

fn blender(env: &Env, args: &[&str]) -> serde_json::Value {
    // Blender prints lines of its own (the import's timing) beside the script's one object.
    let mut got = common::program_json(
        env,
        "WAVEDB_BLENDER_PYTHON",
        "python3",
        "blender_read.py",
        args,
    );
    assert_eq!(got.len(), 1, "{got:?}");
    got.remove(0)
}

/// The highest y of the mesh: what Blender's z must be once it turned y up to z up.
fn y_max(m: &Mesh) -> f64 {
    m.positions
        .chunks_exact(3)
        .map(|p| p[1] as f64)
        .fold(f64::MIN, f64::max)
}

fn close(a: &serde_json::Value, b: f64) -> bool {
    (a.as_f64().unwrap() - b).abs() < 1e-6
}

#[test]
#[ignore = "needs a Python with the bpy package: WAVEDB_BLENDER_PYTHON (see the module doc)"]
fn blender_imports_the_stage_as_one_animated_object_and_the_frames_upright() {
    let env = Env::new(TINY);
    env.run_ok(&[]);
    let dir = "out/tiny/alpha-1/meshes";
    let frames: Vec<Mesh> = (0..7)
        .map(|k| {
            let p = env.dir.path().join(dir).join(format!("frame_{k:04}.ply"));
            ply::read(&std::fs::read(p).unwrap()).unwrap()
        })
        .collect();

    let usd = blender(&env, &["usd", &format!("{dir}/water.usda"), "7"]);
    assert_eq!(usd["result"], serde_json::json!(["FINISHED"]));
    // One object whose mesh a Mesh Sequence Cache modifier changes; the guide tank is left out.
    assert_eq!(
        usd["objects"],
        serde_json::json!([{"name": "surface", "type": "MESH", "modifiers": ["MESH_SEQUENCE_CACHE"]}])
    );
    assert_eq!(
        (&usd["frame_start"], &usd["frame_end"]),
        (&0.into(), &6.into())
    );
    for (k, m) in frames.iter().enumerate() {
        let got = &usd["frames"][k]["surface"];
        assert_eq!(got["vertices"], m.vertex_count(), "frame {k}");
        assert_eq!(got["faces"], m.triangle_count(), "frame {k}");
        assert!(
            close(&got["z_max"], y_max(m)),
            "frame {k}: {got} against y {}",
            y_max(m)
        );
    }
    // Frames change: the sequence is animated, not the first frame held.
    assert_ne!(
        usd["frames"][0]["surface"]["vertices"],
        usd["frames"][6]["surface"]["vertices"]
    );

    // A y-up PLY frame with Forward −Z, Up Y; a z-up one with Blender's defaults.
    let ply_y = blender(
        &env,
        &["ply", "NEGATIVE_Z", "Y", &format!("{dir}/frame_0003.ply")],
    );
    env.run_ok(&["--set", "stages.mesh.up_axis=\"z\""]);
    let ply_z = blender(&env, &["ply", "Y", "Z", &format!("{dir}/frame_0003.ply")]);
    for got in [&ply_y, &ply_z] {
        let f = &got["frames"][0]["frame_0003"];
        assert_eq!(f["vertices"], frames[3].vertex_count());
        assert!(close(&f["z_max"], y_max(&frames[3])), "{got}");
    }
}
