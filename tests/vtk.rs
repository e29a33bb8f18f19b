//! The ParaView exports read back by VTK's own readers (`tests/vtk_read.py`), and what they
//! read checked against the CSV export and the pipeline's parameters.
//!
//! Ignored by default: it needs a Python with the `vtk` package (PyPI). `.ci/run` installs one
//! and runs it; by hand:
//!
//! ```text
//! python3 -m venv target/vtk-venv && target/vtk-venv/bin/pip install vtk
//! WAVEDB_VTK_PYTHON=target/vtk-venv/bin/python cargo test --test vtk -- --ignored
//! ```

mod common;

use std::path::Path;

use common::{Env, TINY};

/// Runs the reader script on `collections` (paths relative to the work directory); one JSON
/// value per collection.
fn vtk_read(env: &Env, collections: &[&str]) -> Vec<serde_json::Value> {
    common::program_json(
        env,
        "WAVEDB_VTK_PYTHON",
        "python3",
        "vtk_read.py",
        collections,
    )
}

/// One CSV frame's rows: (vx, vy, p, kind) of every particle.
fn csv_rows(text: &str) -> Vec<(f64, f64, f64, String)> {
    text.lines()
        .skip(1)
        .map(|l| {
            let c: Vec<&str> = l.split(',').collect();
            let num = |k: usize| c[k].parse::<f64>().unwrap();
            (num(2), num(3), num(4), c[5].to_string())
        })
        .collect()
}

fn close(a: f64, b: f64, rel: f64) -> bool {
    (a - b).abs() <= rel * a.abs().max(b.abs()).max(1e-12)
}

#[test]
#[ignore = "needs a Python with the vtk package: WAVEDB_VTK_PYTHON (see the module doc)"]
fn exports_open_in_vtk_readers() {
    let env = Env::new(TINY);
    env.run_ok(&[]);
    let member = "simulate[column_height=0.14]";
    for (node, format, out) in [
        (member, "csv", "csv"),
        (member, "vtk", "vtk"),
        ("grid[column_height=0.14]", "vtk", "grid"),
    ] {
        env.wavedb_ok(&["export", "p.toml", node, "--format", format, "--out", out]);
    }
    let read = |f: &str| std::fs::read_to_string(env.dir.path().join(f)).unwrap();
    let times: Vec<f64> = read("csv/index.csv")
        .lines()
        .skip(1)
        .map(|l| l.split(',').nth(1).unwrap().parse().unwrap())
        .collect();
    assert_eq!(times.len(), 7);
    let meshes = [
        "out/tiny/alpha-1/meshes/meshes.pvd",
        "out/tiny/alpha-0.4/meshes/meshes.pvd",
    ];
    let mut collections = vec!["vtk/particles.pvd", "grid/density.pvd"];
    collections.extend(meshes);
    let got = vtk_read(&env, &collections);
    assert_eq!(got.len(), collections.len());
    for c in &got {
        let sets = c["sets"].as_array().unwrap();
        let steps: Vec<f64> = sets
            .iter()
            .map(|s| s["timestep"].as_f64().unwrap())
            .collect();
        assert_eq!(steps, times, "{}: the frames' times", c["collection"]);
        for s in sets {
            assert_eq!(s["errors"], 0, "{}: {s}", c["collection"]);
            // Binary: the arrays sit in the appended section, none is ASCII.
            let dir = Path::new(c["collection"].as_str().unwrap())
                .parent()
                .unwrap();
            let file =
                std::fs::read(env.dir.path().join(dir).join(s["file"].as_str().unwrap())).unwrap();
            let text = String::from_utf8_lossy(&file);
            assert!(
                text.contains("<AppendedData encoding=\"raw\">"),
                "{}",
                s["file"]
            );
            assert!(!text.contains("format=\"ascii\""), "{}", s["file"]);
        }
    }

    // Particles: the same particles, kinds, speeds and pressures as the CSV export says.
    for (k, s) in got[0]["sets"].as_array().unwrap().iter().enumerate() {
        let rows = csv_rows(&read(&format!("csv/frame_{k:04}.csv")));
        assert_eq!(s["type"], "UnstructuredGrid");
        assert_eq!(s["class"], "vtkUnstructuredGrid");
        assert_eq!(s["points"], rows.len(), "frame {k}");
        assert_eq!(s["cells"], rows.len(), "one vertex cell per particle");
        let a = &s["arrays"];
        assert_eq!(a["velocity"]["components"], 3);
        assert_eq!(a["pressure"]["components"], 1);
        for name in ["velocity", "pressure", "kind"] {
            assert_eq!(a[name]["tuples"], rows.len(), "{name}");
        }
        for (code, kind) in ["fluid", "wall", "dummy"].iter().enumerate() {
            let n = rows.iter().filter(|r| r.3 == *kind).count();
            assert!(n > 0, "frame {k} has {kind} particles");
            assert_eq!(
                a["kind"]["counts"][code.to_string()],
                n,
                "frame {k}: {kind}"
            );
        }
        let p_max = rows.iter().map(|r| r.2).fold(f64::MIN, f64::max);
        let speed = rows.iter().map(|r| r.0.hypot(r.1)).fold(0.0, f64::max);
        let vtk_p = a["pressure"]["max"].as_f64().unwrap();
        let vtk_speed = a["velocity"]["max"].as_f64().unwrap();
        assert!(close(vtk_p, p_max, 1e-6), "frame {k}: p {vtk_p} vs {p_max}");
        assert!(
            close(vtk_speed, speed, 1e-6),
            "frame {k}: |v| {vtk_speed} vs {speed}"
        );
        if k > 0 {
            assert!(p_max > 0.0 && speed > 0.0, "frame {k}: the water moves");
        }
    }

    // Density grid (eq. 3): the tiny pipeline's tank 0.6 × 0.3 m sampled at its default cell,
    // one l0 = 0.02 m. The density integrates to the fluid's area, N l0², within 12%:
    // measured 0.91 N l0² on the initial lattice, whose particles sit at the centres of the
    // grid's cells, where V is lowest (its range over a lattice cell is [0.91, 1.07], module
    // doc of `field::grid`), then 0.93–0.99 as the water moves off the lattice.
    let fluid: Vec<usize> = (0..times.len())
        .map(|k| {
            let rows = csv_rows(&read(&format!("csv/frame_{k:04}.csv")));
            rows.iter().filter(|r| r.3 == "fluid").count()
        })
        .collect();
    for (k, s) in got[1]["sets"].as_array().unwrap().iter().enumerate() {
        assert_eq!(s["type"], "ImageData");
        assert_eq!(s["class"], "vtkImageData");
        assert_eq!(s["dimensions"], serde_json::json!([31, 16, 1]), "frame {k}");
        let spacing = s["spacing"][0].as_f64().unwrap();
        assert!(close(spacing, 0.02, 1e-9), "{spacing}");
        let d = &s["arrays"]["density"];
        assert_eq!(d["tuples"], 31 * 16);
        let (lo, hi) = (d["min"].as_f64().unwrap(), d["max"].as_f64().unwrap());
        assert!(
            lo >= 0.0 && hi > 0.9 && hi < 1.3,
            "frame {k}: density in [{lo}, {hi}]"
        );
        let area = s["integral"].as_f64().unwrap();
        let want = fluid[k] as f64 * 0.02 * 0.02;
        assert!(
            close(area, want, 0.12),
            "frame {k}: ∫V = {area} m², N l0² = {want}"
        );
    }

    // Meshes: one PolyData per PLY frame, with its points, triangles and normals; closed
    // surfaces inside the slab the tank sweeps over the edit's width (0.3 m) with at most a
    // cell of padding.
    for c in &got[2..] {
        let dir = Path::new(c["collection"].as_str().unwrap())
            .parent()
            .unwrap();
        let plys = std::fs::read_dir(env.dir.path().join(dir))
            .unwrap()
            .filter(|e| e.as_ref().unwrap().path().extension() == Some("ply".as_ref()))
            .count();
        assert_eq!(
            c["sets"].as_array().unwrap().len(),
            plys,
            "{}",
            c["collection"]
        );
        for (k, s) in c["sets"].as_array().unwrap().iter().enumerate() {
            assert_eq!(s["type"], "PolyData");
            assert_eq!(s["class"], "vtkPolyData");
            let vtp = s["file"].as_str().unwrap();
            assert_eq!(vtp, format!("frame_{k:04}.vtp"));
            let ply =
                std::fs::read(env.dir.path().join(dir).join(vtp.replace(".vtp", ".ply"))).unwrap();
            let header = String::from_utf8_lossy(&ply[..ply.len().min(512)]).into_owned();
            let count = |element: &str| -> usize {
                header
                    .lines()
                    .find_map(|l| l.strip_prefix(element))
                    .unwrap()
                    .parse()
                    .unwrap()
            };
            let (vertices, faces) = (count("element vertex "), count("element face "));
            assert!(faces > 0);
            assert_eq!(s["cells"], faces, "{}: frame {k}", c["collection"]);
            assert_eq!(s["points"], vertices, "{}: frame {k}", c["collection"]);
            assert_eq!(s["arrays"]["Normals"]["components"], 3);
            assert_eq!(s["arrays"]["Normals"]["tuples"], vertices);
            assert_eq!(
                s["open_edges"], 0,
                "{}: frame {k} is closed",
                c["collection"]
            );
            assert!(s["volume"].as_f64().unwrap() > 0.0);
            let b = common::f64s(&s["bounds"]);
            let pad = 0.03;
            assert!(b[0] >= -pad && b[1] <= 0.6 + pad, "x {b:?}");
            assert!(b[2] >= -pad && b[3] <= 0.3 + pad, "y {b:?}");
            assert!(b[4] >= -pad && b[5] <= 0.3 + pad, "z {b:?}");
        }
    }
}
