//! The USD stage of each variant's mesh sequence read back by Pixar's USD library
//! (`tests/usd_read.py`), and what it reads checked against the PLY frames of the same run.
//!
//! Ignored by default: it needs a Python with the `usd-core` package (PyPI). `.ci/run`
//! installs one and runs it; by hand:
//!
//! ```text
//! python3 -m venv target/vtk-venv && target/vtk-venv/bin/pip install usd-core
//! WAVEDB_USD_PYTHON=target/vtk-venv/bin/python cargo test --test usd -- --ignored
//! ```

mod common;

use std::path::Path;

use common::{Env, TINY};
use wavedb::mesh::ply;

fn usd_read(env: &Env, stages: &[&str]) -> Vec<serde_json::Value> {
    common::program_json(env, "WAVEDB_USD_PYTHON", "python3", "usd_read.py", stages)
}

fn point(m: &wavedb::mesh::Mesh, k: usize) -> Vec<f64> {
    m.positions[3 * k..3 * k + 3]
        .iter()
        .map(|&v| v as f64)
        .collect()
}

#[test]
#[ignore = "needs a Python with the usd-core package: WAVEDB_USD_PYTHON (see the module doc)"]
fn each_variants_stage_holds_its_frames_as_time_samples() {
    let env = Env::new(TINY);
    env.run_ok(&[]);
    let z = Env::new(TINY);
    z.run_ok(&["--set", "stages.mesh.up_axis=\"z\""]);
    let stages = [
        "out/tiny/alpha-1/meshes/water.usda",
        "out/tiny/alpha-0.4/meshes/water.usda",
    ];
    let got = usd_read(&env, &stages);
    let got_z = usd_read(&z, &stages[..1]);
    for (st, (s, e)) in stages
        .iter()
        .zip(&got)
        .map(|(p, s)| (p, (s, &env)))
        .chain([(&stages[0], (&got_z[0], &z))])
    {
        assert_eq!(s["errors"], serde_json::json!([]), "{st}");
        assert_eq!(s["meters_per_unit"], 1.0);
        // Tiny stores 6 frames over 0.24 s: 25 a second, codes 0 to 6.
        assert_eq!(s["codes_per_second"], 25.0);
        assert_eq!(
            (s["start"].as_f64(), s["end"].as_f64()),
            (Some(0.0), Some(6.0))
        );
        assert_eq!(s["surface_type"], "Mesh");
        assert_eq!(s["interpolation"], "vertex");
        assert_eq!(
            (&s["tank_type"], &s["tank_purpose"]),
            (&"Mesh".into(), &"guide".into())
        );
        let samples = s["samples"].as_array().unwrap();
        assert_eq!(samples.len(), 7, "{st}: one time sample per frame");
        let dir = e.dir.path().join(Path::new(st).parent().unwrap());
        for (k, smp) in samples.iter().enumerate() {
            assert_eq!(smp["time"], k as f64);
            let m =
                ply::read(&std::fs::read(dir.join(format!("frame_{k:04}.ply"))).unwrap()).unwrap();
            assert!(m.triangle_count() > 0);
            assert_eq!(smp["points"], m.vertex_count(), "{st} frame {k}");
            assert_eq!(smp["normals"], m.vertex_count(), "{st} frame {k}");
            assert_eq!(smp["faces"], m.triangle_count(), "{st} frame {k}");
            assert_eq!(smp["corners"], 3 * m.triangle_count());
            assert_eq!(smp["indices"], 3 * m.triangle_count());
            // The same coordinates as the PLY file, to f32.
            let first: Vec<f64> = common::f64s(&smp["first"]);
            let last: Vec<f64> = common::f64s(&smp["last"]);
            assert_eq!(first, point(&m, 0), "{st} frame {k}");
            assert_eq!(last, point(&m, m.vertex_count() - 1), "{st} frame {k}");
        }
    }
    assert_eq!(got[0]["up_axis"], "Y");
    assert_eq!(got_z[0]["up_axis"], "Z");
}
