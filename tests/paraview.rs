//! The ParaView collections opened by ParaView itself (`pvbatch tests/paraview_read.py`), as
//! the README's "Opening the results" says: each `.pvd` a time series at the simulation's
//! times, each mesh step with its PLY frame's points and triangles.
//!
//! Ignored by default: it needs ParaView's `pvbatch` (Debian: `paraview` and
//! `python3-paraview`), which `.ci/run` installs; by hand `cargo test --test paraview --
//! --ignored` (`WAVEDB_PVBATCH` names another `pvbatch`).

mod common;

use common::{Env, TINY};
use wavedb::mesh::ply;

#[test]
#[ignore = "needs ParaView's pvbatch (Debian: paraview and python3-paraview)"]
fn paraview_opens_every_collection_as_a_time_series() {
    let env = Env::new(TINY);
    env.run_ok(&[]);
    let member = "simulate[column_height=0.14]";
    env.wavedb_ok(&[
        "export", "p.toml", member, "--format", "vtk", "--out", "vtk",
    ]);
    env.wavedb_ok(&[
        "export",
        "p.toml",
        "grid[column_height=0.14]",
        "--format",
        "vtk",
        "--out",
        "grid",
    ]);
    let meshes = "out/tiny/alpha-1/meshes";
    let collections = [
        "vtk/particles.pvd".to_string(),
        "grid/density.pvd".into(),
        format!("{meshes}/meshes.pvd"),
    ];
    let args: Vec<&str> = collections.iter().map(String::as_str).collect();
    let got = common::program_json(&env, "WAVEDB_PVBATCH", "pvbatch", "paraview_read.py", &args);
    assert_eq!(got.len(), 3);
    // Tiny stores 7 frames, 0.04 s apart.
    for c in &got {
        assert_eq!(c["reader"], "PVDReader", "{c}");
        let steps = c["steps"].as_array().unwrap();
        let times: Vec<f64> = steps.iter().map(|s| s["time"].as_f64().unwrap()).collect();
        assert_eq!(times.len(), 7, "{c}");
        for (k, t) in times.iter().enumerate() {
            assert!(
                (t - 0.04 * k as f64).abs() < 1e-12,
                "{}: step {k} at {t}",
                c["collection"]
            );
        }
        for s in steps {
            assert!(s["points"].as_u64().unwrap() > 0, "{c}");
        }
    }
    assert_eq!(got[0]["steps"][0]["type"], "vtkUnstructuredGrid");
    assert_eq!(got[1]["steps"][0]["type"], "vtkImageData");
    for (k, s) in got[2]["steps"].as_array().unwrap().iter().enumerate() {
        let p = env
            .dir
            .path()
            .join(meshes)
            .join(format!("frame_{k:04}.ply"));
        let m = ply::read(&std::fs::read(p).unwrap()).unwrap();
        assert_eq!(s["type"], "vtkPolyData");
        assert_eq!(s["points"], m.vertex_count(), "frame {k}");
        assert_eq!(s["cells"], m.triangle_count(), "frame {k}");
    }
}
