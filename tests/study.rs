//! The resolution study through the binary: `compare` stages over resolution sweeps.

mod common;

use common::Env;

const STUDY: &str = include_str!("data/tiny-study.toml");

/// Parses a `compare.csv` into its header and rows of cells.
fn csv(text: &str) -> (Vec<String>, Vec<Vec<String>>) {
    let mut lines = text.lines();
    let header = lines.next().unwrap().split(',').map(String::from).collect();
    // The node id comes first, quoted (it holds commas); the other cells are numbers.
    let rows = lines
        .map(|l| {
            let rest = l.strip_prefix('"').expect("quoted node id");
            let (node, rest) = rest.split_once("\",").expect("closing quote");
            let mut row = vec![node.to_string()];
            row.extend(rest.split(',').map(String::from));
            row
        })
        .collect();
    (header, rows)
}

fn column(header: &[String], rows: &[Vec<String>], name: &str) -> Vec<f64> {
    let k = header
        .iter()
        .position(|h| h == name)
        .unwrap_or_else(|| panic!("{name}"));
    rows.iter().map(|r| r[k].parse().unwrap()).collect()
}

#[test]
fn study_tables_hold_every_variant_with_errors_and_times() {
    let env = Env::new(STUDY);
    env.run_ok(&[]);
    let out = env.dir.path().join("out/tiny-study");

    // The dam break: two spacings, the finer one is the reference (error 0), the coarser one
    // differs; both are compared with the experiment and stay below Ritter's front speed.
    let text = std::fs::read_to_string(out.join("dambreak_front/compare.csv")).unwrap();
    let (h, rows) = csv(&text);
    assert_eq!(
        h,
        [
            "node",
            "dam_l0",
            "size",
            "seconds",
            "front_rms_m",
            "mm_max_rel",
            "mm_mean_rel",
            "ritter_ratio"
        ]
    );
    assert_eq!(rows.len(), 2);
    assert_eq!(column(&h, &rows, "dam_l0"), [0.01, 0.005]);
    let rms = column(&h, &rows, "front_rms_m");
    assert_eq!(rms[1], 0.0);
    assert!(rms[0] > 0.0 && rms[0] < 0.05, "{rms:?}");
    for r in column(&h, &rows, "ritter_ratio") {
        assert!(r > 0.2 && r < 1.0, "front faster than Ritter allows: {r}");
    }
    for e in column(&h, &rows, "mm_max_rel") {
        assert!(e.is_finite() && e < 0.6, "{e}");
    }
    // Half the spacing: 4x the fluid particles, 2x the wall layers' particles.
    let size = column(&h, &rows, "size");
    assert!(
        size[1] > 2.0 * size[0] && size[1] < 4.0 * size[0],
        "{size:?}"
    );
    let secs = column(&h, &rows, "seconds");
    assert!(secs.iter().all(|&s| s > 0.0), "{secs:?}");

    // The wave: 2 spacings x 2 cells; the finest (0.014, 1) is the reference.
    let text = std::fs::read_to_string(out.join("heights/compare.csv")).unwrap();
    let (h, rows) = csv(&text);
    assert_eq!(&h[1..3], ["l0", "cell"]);
    assert_eq!(rows.len(), 4);
    let hr = column(&h, &rows, "h_rms_m");
    let l0 = column(&h, &rows, "l0");
    let cell = column(&h, &rows, "cell");
    for i in 0..4 {
        let reference = l0[i] == 0.014 && cell[i] == 1.0;
        assert_eq!(hr[i] == 0.0, reference, "row {i}: {hr:?}");
        // Height errors are a fraction of the water's height scale (0.14 m).
        assert!(hr[i] < 0.07, "{hr:?}");
    }
    let text = std::fs::read_to_string(out.join("section/compare.csv")).unwrap();
    let (h, rows) = csv(&text);
    let se = column(&h, &rows, "sdf_mean_m");
    assert_eq!(se.iter().filter(|&&e| e == 0.0).count(), 1, "{se:?}");
    assert!(se.iter().all(|&e| e.is_finite() && e < 0.05), "{se:?}");

    // Orders and plots exist for each table.
    let orders = std::fs::read_to_string(out.join("heights/orders.csv")).unwrap();
    assert!(
        orders.starts_with("parameter,error,order,points\nl0,h_rms_m,"),
        "{orders}"
    );
    for f in [
        "dambreak_front/pareto_front_rms_m.svg",
        "dambreak_front/convergence_dam_l0.svg",
        "heights/pareto_h_rms_m.svg",
        "heights/convergence_cell.svg",
        "section/pareto_sdf_mean_m.svg",
    ] {
        let b = std::fs::read_to_string(out.join(f)).unwrap_or_else(|e| panic!("{f}: {e}"));
        assert!(b.starts_with("<svg xmlns") && b.contains("<path"), "{f}");
    }

    // Wall times come from the store's records: rewriting the files from the cache gives the
    // same bytes, and nothing is recomputed.
    let before = std::fs::read(out.join("dambreak_front/compare.csv")).unwrap();
    std::fs::remove_dir_all(&out).unwrap();
    let again = env.run_ok(&[]);
    assert!(again.iter().all(|n| n.status == "hit"));
    let after = std::fs::read(out.join("dambreak_front/compare.csv")).unwrap();
    assert_eq!(before, after);
}

#[test]
fn a_metric_for_another_kind_is_refused_before_anything_runs() {
    let bad = STUDY.replace(
        "inputs = [\"sdf\"]\nmetric = \"section\"\nsection = 0.25",
        "inputs = [\"sdf\"]\nmetric = \"heights\"",
    );
    assert_ne!(bad, STUDY);
    let env = Env::new(&bad);
    let err = env.wavedb_refused(&["run", "p.toml"]);
    assert!(
        err.contains("p.toml") && err.contains("stages.section.metric"),
        "{err}"
    );
    assert!(err.contains("`features`"), "{err}");
    assert!(
        !env.dir.path().join("cache").exists(),
        "a refused pipeline touched the cache"
    );
}

#[test]
fn a_sweep_that_is_not_a_resolution_is_refused_before_anything_runs() {
    // Spacing zipped with viscosity: the variants differ in `z`, a pair of values and not a
    // number.
    let zipped = STUDY.replace(
        "l0 = { sweep = [0.02, 0.014], role = \"variant\" }",
        "l0 = { sweep = [0.02, 0.014], role = \"variant\", zip = \"z\" }\nviscosity = { sweep = [1e-6, 2e-6], zip = \"z\" }",
    );
    assert_ne!(zipped, STUDY);
    let env = Env::new(&zipped);
    let o = env.wavedb(&["run", "p.toml", "--json"]);
    assert_eq!(o.status.code(), Some(2));
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(err.contains("p.toml:"), "{err}");
    assert!(
        err.contains("stages.heights.inputs") || err.contains("stages.section.inputs"),
        "{err}"
    );
    assert!(err.contains("`z`") && err.contains("not a number"), "{err}");
    // It points at both zipped sweeps, where the `wave` stage declares them.
    for (key, text) in [
        ("stages.wave.l0", "l0 = { sweep = [0.02, 0.014]"),
        ("stages.wave.viscosity", "viscosity = { sweep"),
    ] {
        let line = 1 + zipped.lines().position(|l| l.starts_with(text)).unwrap();
        assert!(
            err.contains(&format!("`{key}` of `wave` is set at p.toml:{line}:")),
            "{key}: {err}"
        );
    }
    assert!(
        o.stdout.is_empty(),
        "nothing ran: {}",
        String::from_utf8_lossy(&o.stdout)
    );
    assert!(
        !env.dir.path().join("cache").exists(),
        "a refused pipeline touched the cache"
    );
}

/// `metric = "edit"` tabulates each edit's own errors against the database size and the slice
/// count, with each variant's cost, and says how far the target lies beyond what the members
/// reach: here a target rising to 0.5 m, far above any member.
#[test]
fn edit_quality_is_tabulated_against_members_and_slices() {
    let env = Env::new(include_str!("data/tiny-members.toml"));
    let rows = env.run_ok(&[]);
    assert_eq!(rows.iter().filter(|n| n.stage == "simulate").count(), 3);
    let out = env.dir.path().join("out/tiny-members/quality");
    let (h, rows) = csv(&std::fs::read_to_string(out.join("compare.csv")).unwrap());
    assert_eq!(
        h,
        [
            "node",
            "members",
            "slices",
            "size",
            "seconds",
            "peak_error_m",
            "simultaneous_error_m",
            "seam_m",
            "seam_field_m",
            "band_gap_m"
        ]
    );
    assert_eq!(column(&h, &rows, "members"), [2.0, 2.0, 3.0, 3.0]);
    assert_eq!(column(&h, &rows, "slices"), [3.0, 5.0, 3.0, 5.0]);
    assert_eq!(column(&h, &rows, "size"), [2.0, 2.0, 3.0, 3.0]);
    // A larger database costs more: its simulations are part of each variant's cost.
    let seconds = column(&h, &rows, "seconds");
    assert!(seconds.iter().all(|&s| s > 0.0), "{seconds:?}");
    assert!(seconds[2] > seconds[0], "{seconds:?}");
    // Each row's errors are the variant's own, as its selection reports them.
    let sel: serde_json::Value = serde_json::from_slice(
        &std::fs::read(
            env.dir
                .path()
                .join("out/tiny-members/members-3_slices-5/selection.json"),
        )
        .unwrap(),
    )
    .unwrap();
    let m = &sel["metrics"];
    assert_eq!(
        column(&h, &rows, "peak_error_m")[3],
        m["peak_error"].as_f64().unwrap()
    );
    assert_eq!(column(&h, &rows, "seam_m")[3], m["seam"].as_f64().unwrap());
    // The target's top is far above every member: the gap is reported, and it bounds the
    // peak error from below (the error cannot be smaller than what no member reaches).
    let gap = column(&h, &rows, "band_gap_m");
    let peak = column(&h, &rows, "peak_error_m");
    for (g, p) in gap.iter().zip(&peak) {
        assert!(*g > 0.1 && p >= g, "gap {g}, peak error {p}");
    }
    // No error is measured against a reference, so there are no orders.
    assert!(!out.join("orders.csv").exists());
    assert!(out.join("pareto_band_gap_m.svg").exists());
}

/// `metric = "noise"` over an ensemble: each seed perturbs the initial particles (other
/// simulations than the unperturbed scene's, and than each other's), and the table sets the
/// members' difference against the ensemble's spread for members 1 and 2 apart.
#[test]
fn the_noise_floor_of_an_ensemble_is_tabulated_per_member_distance() {
    let env = Env::new(include_str!("data/tiny-noise.toml"));
    let rows = env.run_ok(&[]);
    let sims: Vec<_> = rows.iter().filter(|n| n.stage == "simulate").collect();
    assert_eq!(sims.len(), 6);
    let digests: std::collections::BTreeSet<_> = sims.iter().map(|n| n.digest.clone()).collect();
    assert_eq!(digests.len(), 6, "every seed gives other particles");
    // Without `perturb` the scene is the unperturbed one: another key and output.
    let text = include_str!("data/tiny-noise.toml");
    let without_noise = &text[..text.find("[stages.noise]").unwrap()];
    let plain = Env::new(&without_noise.replace(
        "perturb = { amplitude = 0.01, seed = { sweep = [1, 2], role = \"variant\" } }\n",
        "",
    ));
    let plain_rows = plain.run_ok(&["--target", "simulate"]);
    for p in plain_rows.iter().filter(|n| n.stage == "simulate") {
        assert!(!digests.contains(&p.digest), "{}", p.id);
    }
    let out = env.dir.path().join("out/tiny-noise/noise");
    let (h, rows) = csv(&std::fs::read_to_string(out.join("compare.csv")).unwrap());
    assert_eq!(
        h,
        [
            "node",
            "column_height_spacing",
            "size",
            "seconds",
            "neighbour_m",
            "spread_m",
            "signal_ratio",
            "h_neighbour_m",
            "h_spread_m",
            "h_signal_ratio"
        ]
    );
    let spacing = column(&h, &rows, "column_height_spacing");
    assert_eq!(rows.len(), 2);
    assert!((spacing[0] - 0.02).abs() < 1e-12 && (spacing[1] - 0.04).abs() < 1e-12);
    let (n, s, r) = (
        column(&h, &rows, "neighbour_m"),
        column(&h, &rows, "spread_m"),
        column(&h, &rows, "signal_ratio"),
    );
    for k in 0..2 {
        assert!(n[k] > 0.0 && s[k] > 0.0, "{n:?} {s:?}");
        assert!((r[k] - n[k] / s[k]).abs() < 1e-9 * r[k]);
    }
    assert!(out.join("signal_ratio.svg").exists());
    // One seed is no ensemble, and variants that differ in more than the seed are not one
    // scene: both refused at plan time, before any simulation.
    let one = Env::new(&include_str!("data/tiny-noise.toml").replace("[1, 2]", "[1]"));
    let msg = one.wavedb_refused(&["plan", "p.toml"]);
    assert!(msg.contains("needs an ensemble"), "{msg}");
    let mixed = Env::new(&include_str!("data/tiny-noise.toml").replace(
        "column = { width = 0.12,",
        "column = { width = { sweep = [0.1, 0.12], role = \"variant\" },",
    ));
    let msg = mixed.wavedb_refused(&["plan", "p.toml"]);
    assert!(
        msg.contains("differ in") && msg.contains("column_width"),
        "{msg}"
    );
    // A perturbation of 0 is refused where it is written.
    let bad = Env::new(
        &include_str!("data/tiny-noise.toml").replace("amplitude = 0.01", "amplitude = 0.0"),
    );
    let msg = bad.wavedb_refused(&["plan", "p.toml"]);
    assert!(
        msg.contains("p.toml:15") && msg.contains("perturb.amplitude"),
        "{msg}"
    );
}

/// `metric = "interpolation"`: three members, one triple; the half-way blend of the outer
/// two is compared with the middle one over the frames.
#[test]
fn the_half_way_blend_of_two_members_is_measured_against_the_one_between() {
    let env = Env::new(include_str!("data/tiny-interpolation.toml"));
    env.run_ok(&[]);
    let out = env.dir.path().join("out/tiny-interpolation/interpolation");
    let (h, rows) = csv(&std::fs::read_to_string(out.join("compare.csv")).unwrap());
    assert_eq!(rows.len(), 1, "{rows:?}");
    assert_eq!(rows[0][0], "sdf[column_height=0.12]");
    assert_eq!(column(&h, &rows, "column_height"), [0.12]);
    assert!((column(&h, &rows, "column_height_spacing")[0] - 0.02).abs() < 1e-12);
    assert_eq!(column(&h, &rows, "size"), [7.0], "frames");
    let blend = column(&h, &rows, "blend_mean_m")[0];
    let p95 = column(&h, &rows, "blend_p95_m")[0];
    let nearest = column(&h, &rows, "nearest_mean_m")[0];
    assert!(
        blend.is_finite() && blend >= 0.0 && p95 >= blend,
        "{blend} {p95}"
    );
    // The nearer member is 2 cm of column height off: its surface lies farther away than
    // the blend's.
    assert!(nearest > blend, "{nearest} {blend}");
    assert!(out.join("interpolation.svg").exists());
}
