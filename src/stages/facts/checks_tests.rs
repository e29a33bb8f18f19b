//! Unit tests of every kind's plan-time check ([`super::super::Kind::facts`]), each against
//! facts built by hand (the propagation through a whole graph is tested with the graph, in
//! `engine`).

use super::*;
use crate::field::grid::{GridParams, tank_grid};
use crate::stages::kind;

fn meta(id: &str) -> NodeMeta {
    NodeMeta {
        id: id.into(),
        stage: id.split('[').next().unwrap().into(),
        coords: vec![],
        sweeps: vec![],
        variant: "default".into(),
        member: String::new(),
    }
}

/// The scene of `tiny.toml`: a 0.6 × 0.3 m tank at l0 = 0.02, 7 frames over 0.24 s.
fn scene(node: &str) -> SceneFacts {
    SceneFacts {
        node: node.into(),
        stage: "simulate".into(),
        l0: 0.02,
        tank: [0.6, 0.3],
        duration: 0.24,
        frames: 7,
        gravity: 9.81,
        column: [0.12, 0.14],
        still_depth: 0.04,
    }
}

fn grid_of(s: &SceneFacts, cell: f64, node: &str) -> GridFacts {
    let p = GridParams {
        cell,
        ..GridParams::default()
    };
    GridFacts {
        node: node.into(),
        stage: "grid".into(),
        grid: tank_grid(s.tank, s.l0, &p),
    }
}

/// The facts of a database (grid, sdf or features) of `s` at grid `cell`.
fn db(s: SceneFacts, cell: f64) -> Facts {
    let grid = grid_of(&s, cell, &s.node.replace("simulate", "grid"));
    Facts {
        scene: Some(s),
        grid: Some(grid),
        members: Some(2),
        tile: None,
        meshes: None,
        memory: None,
    }
}

/// Runs kind `k`'s plan-time check with parameters `toml` (checked as the engine does) and
/// inputs `inputs` (per port).
fn facts(k: &str, toml: &str, inputs: &[Vec<Facts>]) -> Result<Facts, Conflict> {
    let kind = kind(k).unwrap();
    let params = kind.check(&toml::from_str(toml).unwrap()).unwrap();
    let metas: Vec<Vec<NodeMeta>> = inputs
        .iter()
        .map(|port| port.iter().map(|_| meta("up")).collect())
        .collect();
    let node = meta(k);
    let ctx = PlanCtx {
        node: &node,
        inputs: metas.iter().map(|p| p.iter().collect()).collect(),
    };
    let refs: Vec<Vec<&Facts>> = inputs.iter().map(|p| p.iter().collect()).collect();
    kind.facts(&ctx, &params, &refs)
}

/// Memory of the machine these checks plan for, bytes.
const MEMORY: f64 = 16e9;

fn keys(c: &Conflict) -> Vec<&str> {
    c.upstream.iter().map(|s| s.key.as_str()).collect()
}

fn sim_facts() -> Facts {
    Facts {
        scene: Some(scene("simulate")),
        ..Facts::default()
    }
}

#[test]
fn grid_refuses_a_cell_too_coarse_for_the_tank() {
    // 15 l0 = 0.3 m: exactly 2 samples along the 0.3 m height; a little more leaves 1.
    let ok = facts("grid", "cell = 15.0", &[vec![sim_facts()]]).unwrap();
    let g = ok.grid.unwrap();
    assert_eq!((g.grid.nx, g.grid.ny), (3, 2));
    assert_eq!(ok.scene, Some(scene("simulate")));
    let c = facts("grid", "cell = 15.5", &[vec![sim_facts()]]).unwrap_err();
    assert_eq!(c.path, "cell");
    assert!(
        c.message.contains("at most 15.000") && c.message.contains("2 × 1"),
        "{}",
        c.message
    );
    assert_eq!(keys(&c), ["stages.simulate.tank", "stages.simulate.l0"]);
    // Without the scene's facts nothing is known and nothing refused.
    assert_eq!(
        facts("grid", "cell = 20.0", &[vec![Facts::default()]]),
        Ok(Facts::default())
    );
}

/// Each kind's memory need, checked against a machine of [`MEMORY`] bytes.
fn fits(f: &Facts) -> Result<(), Conflict> {
    let limit = MemoryLimit {
        bytes: MEMORY,
        request: None,
    };
    fits_memory(f.memory.as_ref().expect("a memory need"), Some(&limit))
}

#[test]
fn nodes_that_cannot_fit_in_memory_are_refused() {
    // The tiny scene's grid at cell 0.05 (0.001 m): 601 × 301 samples, 4 bytes each, so
    // 0.72 MB a frame: 8001 frames are 5.8 GB a member, 100001 frames 72 GB.
    let frames = |n: usize| {
        let mut s = scene("simulate");
        s.frames = n;
        s
    };
    let with = |n: usize| Facts {
        scene: Some(frames(n)),
        ..Facts::default()
    };
    let grid = |n: usize| facts("grid", "cell = 0.05", &[vec![with(n)]]).unwrap();
    assert!(fits(&grid(8001)).is_ok());
    let c = fits(&grid(100_001)).unwrap_err();
    assert_eq!(c.path, "cell");
    assert!(
        c.message.starts_with(
            "the density of 601 × 301 samples (4 bytes each) over 100001 frames would hold at \
             least 72.4 GB"
        ),
        "{}",
        c.message
    );
    assert_eq!(keys(&c), ["stages.simulate.l0", "stages.simulate.frames"]);
    // A distance field is computed from the member's density, both held at once: 20001
    // frames fit 16 GB as a density (14.5 GB) but not with the field beside it (28.9 GB).
    assert!(fits(&grid(20_001)).is_ok());
    let c = fits(&facts("sdf", "", &[vec![grid(20_001)]]).unwrap()).unwrap_err();
    assert_eq!(c.path, "inputs");
    assert!(c.message.contains("28.9 GB"), "{}", c.message);
    // The database holds two blocks of members' densities: members of 5.8 GB are a block
    // each, so any number of them fits 16 GB; members of 14.5 GB do not, two at once.
    let member = |n: usize| db(frames(n), 0.05);
    let many: Vec<Facts> = (0..40).map(|_| member(8001)).collect();
    assert!(fits(&facts("features", "", &[many]).unwrap()).is_ok());
    let c =
        fits(&facts("features", "", &[vec![member(20_001), member(20_001)]]).unwrap()).unwrap_err();
    assert_eq!(c.path, "inputs");
    assert!(
        c.message.contains("2 members (two blocks of 1)") && c.message.contains("28.9 GB"),
        "{}",
        c.message
    );
    assert!(fits(&facts("features", "", &[vec![member(20_001)]]).unwrap()).is_ok());
    // The two N × N matrices of eq. 5 grow as N²: 40,000 one-frame members need 25.6 GB
    // (26.4 GB with two blocks of fields).
    let tiny: Vec<Facts> = (0..40_000).map(|_| member(1)).collect();
    let c = fits(&facts("features", "", &[tiny]).unwrap()).unwrap_err();
    assert!(
        c.message.contains("40000 × 40000 dissimilarities") && c.message.contains("26.4 GB"),
        "{}",
        c.message
    );
    // A simulation stores its fluid in every frame: 0.12 × 0.14 m at l0 = 0.02 is 42
    // particles, 20 bytes each a frame; 100000 frames are 84 MB, but at l0 = 0.0005 (67,200
    // particles) 134 GB.
    let sim = |l0: f64| {
        let toml = format!(
            "l0 = {l0}\nframes = 100000\nduration = 1.0\ntank = {{ length = 0.6, height = 0.3 }}\n\
             column = {{ width = 0.12, height = 0.14 }}\nstill_water = {{ depth = 0.0 }}"
        );
        facts("simulate", &toml, &[]).unwrap()
    };
    assert!(fits(&sim(0.02)).is_ok());
    let c = fits(&sim(0.0005)).unwrap_err();
    assert_eq!(c.path, "frames");
    assert!(c.message.contains("67200 fluid particles"), "{}", c.message);
    // With few frames the solver's own state dominates: at l0 = 0.0002 the column holds
    // 420,000 particles, at least 147 MB of solver state against 17 MB of two frames, so a job
    // of 100 MB cannot hold it and the message points at the spacing.
    let few = facts(
        "simulate",
        "l0 = 0.0002\nframes = 1\nduration = 0.01\ntank = { length = 0.6, height = 0.3 }\n\
         column = { width = 0.12, height = 0.14 }\nstill_water = { depth = 0.0 }",
        &[],
    )
    .unwrap();
    let job = MemoryLimit {
        bytes: 100e6,
        request: None,
    };
    let c = fits_memory(few.memory.as_ref().unwrap(), Some(&job)).unwrap_err();
    assert_eq!(c.path, "l0");
    assert!(
        c.message.contains("420000 fluid particles") && c.message.contains("solver's state"),
        "{}",
        c.message
    );
    let roomy = MemoryLimit {
        bytes: 200e6,
        request: None,
    };
    assert!(fits_memory(few.memory.as_ref().unwrap(), Some(&roomy)).is_ok());
}

#[test]
fn features_refuses_members_on_other_grids_or_frame_counts() {
    let a = db(scene("simulate[h=0.1]"), 1.0);
    let ok = facts("features", "", &[vec![a.clone(), a.clone()]]).unwrap();
    assert_eq!(ok.members, Some(2));
    assert_eq!(ok.grid, a.grid);
    let mut longer = scene("simulate[h=0.14]");
    longer.tank[0] = 0.7;
    let c = facts("features", "", &[vec![a.clone(), db(longer, 1.0)]]).unwrap_err();
    assert_eq!(c.path, "inputs");
    assert!(
        c.message.contains("31 × 16") && c.message.contains("36 × 16"),
        "{}",
        c.message
    );
    assert!(keys(&c).contains(&"stages.simulate.tank"));
    // Same scene, another cell (a grid sweep made members): the cells are named.
    let c = facts(
        "features",
        "",
        &[vec![a.clone(), db(scene("simulate[h=0.14]"), 2.0)]],
    )
    .unwrap_err();
    assert_eq!(keys(&c), ["stages.grid.cell", "stages.grid.cell"]);
    let mut more = scene("simulate[h=0.14]");
    more.frames = 9;
    let c = facts("features", "", &[vec![a, db(more, 1.0)]]).unwrap_err();
    assert!(
        c.message.contains("7 frames") && c.message.contains("9 frames"),
        "{}",
        c.message
    );
    assert_eq!(
        keys(&c),
        ["stages.simulate.frames", "stages.simulate.frames"]
    );
}

#[test]
fn select_refuses_a_section_outside_the_grid() {
    let features = || vec![db(scene("simulate"), 1.0)];
    let select = |s: f64| {
        facts(
            "select",
            &format!("section = {s}\ntarget = {{ preset = \"flat\", height = 0.1 }}"),
            &[features()],
        )
    };
    // Both ends of the grid are inside; the facts pass on to `mesh` and `render`.
    assert_eq!(select(0.0).unwrap().grid, features()[0].grid);
    assert!(select(0.6).is_ok());
    let c = select(0.6001).unwrap_err();
    assert_eq!(c.path, "section");
    assert!(
        c.message.contains("[0, 0.6]") && c.message.contains("0.6 m tank"),
        "{}",
        c.message
    );
    assert_eq!(keys(&c), ["stages.simulate.tank", "stages.grid.cell"]);
    // A grid cell that does not divide the tank ends the grid short of the wall.
    let coarse = vec![db(scene("simulate"), 7.0)];
    let at = |s: f64| {
        facts(
            "select",
            &format!("section = {s}\ntarget = {{ preset = \"flat\", height = 0.1 }}"),
            std::slice::from_ref(&coarse),
        )
    };
    assert!(at(0.56).is_ok());
    assert!(at(0.57).is_err());
}

/// A database of two members, both all air for two frames, on grid `g`.
fn blank_database(g: crate::field::Grid2) -> crate::features::Database {
    let fields = crate::field::Fields {
        grid: g,
        times: vec![0.0, 0.1],
        data: vec![0.0; 2 * g.len()],
    };
    crate::features::build_database(&[("a".into(), &fields), ("b".into(), &fields)], 0.5).unwrap()
}

/// The plan-time rule is the one `select` applies when it runs (`Database::section`), at the
/// ends of the grid and beyond.
#[test]
fn plan_and_run_agree_on_the_section_range() {
    let s = scene("simulate");
    let g = grid_of(&s, 7.0, "grid").grid;
    let database = blank_database(g);
    let last = g.x(g.nx - 1);
    for x in [
        -1e-3,
        -1e-12,
        0.0,
        0.3,
        last - 1e-12,
        last,
        last + 1e-12,
        last + 1e-6,
        0.6,
        5.0,
    ] {
        // Negative sections are refused by the parameter check itself.
        if x < 0.0 {
            assert!(database.section(x).is_none() || x > -1e-9 * g.cell, "{x}");
            continue;
        }
        let plan = facts(
            "select",
            &format!("section = {x:e}\ntarget = {{ preset = \"flat\", height = 0.1 }}"),
            &[vec![db(s.clone(), 7.0)]],
        );
        assert_eq!(
            plan.is_ok(),
            database.section(x).is_some(),
            "section {x}: plan {plan:?}"
        );
    }
}

#[test]
fn mesh_refuses_frames_the_members_do_not_have() {
    let inputs = |frames: usize| {
        let mut s = scene("simulate");
        s.frames = frames;
        vec![vec![Facts::default()], vec![db(s.clone(), 1.0), db(s, 1.0)]]
    };
    let m = facts("mesh", "frames = \"0..7:2\"", &inputs(7))
        .unwrap()
        .meshes
        .unwrap();
    assert_eq!((m.meshed, m.preview, m.kept), (4, 4, 4));
    let m = facts("mesh", "preview = 10", &inputs(7))
        .unwrap()
        .meshes
        .unwrap();
    assert_eq!((m.meshed, m.preview, m.kept), (7, 10, 7));
    for bad in ["frames = [0, 7]", "frames = \"0..8\"", "frames = \"9..\""] {
        let c = facts("mesh", bad, &inputs(7)).unwrap_err();
        assert_eq!(c.path, "frames", "{bad}");
        assert!(
            c.message.contains("store 7 frames over 0.24 s"),
            "{bad}: {}",
            c.message
        );
        assert_eq!(keys(&c), ["stages.simulate.frames"]);
        assert!(facts("mesh", bad, &inputs(10)).is_ok(), "{bad}");
    }
    // Distance fields of members on different grids cannot be stacked.
    let mut i = inputs(7);
    i[1][1] = db(scene("simulate"), 2.0);
    assert_eq!(facts("mesh", "", &i).unwrap_err().path, "inputs");
}

#[test]
fn render_refuses_more_frames_than_mesh_keeps() {
    let mesh = |meshed: usize, preview: usize| {
        vec![
            vec![Facts {
                meshes: Some(MeshFacts {
                    node: "mesh[alpha=1]".into(),
                    stage: "mesh".into(),
                    meshed,
                    preview,
                    kept: crate::mesh::spread(meshed, preview).len(),
                }),
                ..Facts::default()
            }],
            vec![Facts::default()],
        ]
    };
    assert!(facts("render", "frames = 4", &mesh(7, 4)).is_ok());
    let c = facts("render", "frames = 2", &mesh(7, 1)).unwrap_err();
    assert_eq!(c.path, "frames");
    assert!(
        c.message.contains("preview = 2") && c.message.contains("at most `frames = 1`"),
        "{}",
        c.message
    );
    assert_eq!(keys(&c), ["stages.mesh.preview"]);
    // With fewer meshed frames than asked, every meshed frame is shown: no conflict.
    assert!(facts("render", "frames = 8", &mesh(3, 4)).is_ok());
    let c = facts("render", "frames = 1", &mesh(7, 0)).unwrap_err();
    assert!(!c.message.contains("at most"), "{}", c.message);
}

/// The Martin & Moyce dam break of `tiny-study.toml`: a = 0.05 m, n² = 2, dry bed, 0.16 s.
fn dambreak(node: &str) -> Facts {
    Facts {
        scene: Some(SceneFacts {
            node: node.into(),
            stage: "dambreak".into(),
            l0: 0.01,
            tank: [0.3, 0.12],
            duration: 0.16,
            frames: 17,
            gravity: 9.81,
            column: [0.05, 0.1],
            still_depth: 0.0,
        }),
        ..Facts::default()
    }
}

#[test]
fn compare_front_checks_the_experiment_against_the_simulations() {
    let mm = "metric = \"front\"\nexperiment = \"martin-moyce\"\n";
    let two = || vec![vec![dambreak("d[l0=0.01]"), dambreak("d[l0=0.005]")]];
    assert!(facts("compare", mm, &two()).is_ok());
    // T at the end: 0.16 √(2 · 9.81 / 0.05) = 3.169.
    assert!(facts("compare", &format!("{mm}t_max = 3.16"), &two()).is_ok());
    let c = facts("compare", &format!("{mm}t_max = 3.2"), &two()).unwrap_err();
    assert_eq!(c.path, "t_max");
    assert!(
        c.message.contains("T = 3.169") && c.message.contains("duration ≥ 0.1616"),
        "{}",
        c.message
    );
    assert_eq!(keys(&c), ["stages.dambreak.duration"]);
    let c = facts("compare", &format!("{mm}gravity = 9.8"), &two()).unwrap_err();
    assert_eq!(
        (c.path.as_str(), keys(&c)),
        ("gravity", vec!["stages.dambreak.gravity"])
    );
    let mut wet = two();
    wet[0][1].scene.as_mut().unwrap().still_depth = 0.01;
    let c = facts("compare", mm, &wet).unwrap_err();
    assert_eq!(c.path, "experiment");
    assert!(
        c.message.contains("dry bed") && c.message.contains("d[l0=0.005]"),
        "{}",
        c.message
    );
    // A level above the still water finds the column's front again.
    assert!(facts("compare", &format!("{mm}level = 0.02"), &wet).is_ok());
    let mut squat = two();
    squat[0][0].scene.as_mut().unwrap().column = [0.05, 0.08];
    let c = facts("compare", mm, &squat).unwrap_err();
    assert!(c.message.contains("column.height = 0.1"), "{}", c.message);
    // The column is judged as released on the lattice, as the run measures it: declared
    // 0.05 × 0.1 m, at l0 = 0.03 it holds 2 × 3 sites, 0.06 × 0.09 m (n² = 1.5).
    let on_lattice = |w: f64, h: f64| {
        let toml = format!(
            "l0 = 0.03\nduration = 0.3\nframes = 10\ntank = {{ length = 0.6, height = 0.3 }}\n\
             column = {{ width = {w}, height = {h} }}\nstill_water = {{ depth = 0.0 }}"
        );
        facts("simulate", &toml, &[]).unwrap()
    };
    let coarse = on_lattice(0.05, 0.1);
    let [a, h] = coarse.scene.as_ref().unwrap().column;
    assert!(
        (a - 0.06).abs() < 1e-12 && (h - 0.09).abs() < 1e-12,
        "{a} × {h}"
    );
    let c = facts("compare", mm, &[vec![coarse]]).unwrap_err();
    assert!(
        c.message
            .contains("is 0.06 m wide and 0.09 m tall on its lattice")
            && c.message.contains("set column.height = 0.12"),
        "{}",
        c.message
    );
    assert!(facts("compare", mm, &[vec![on_lattice(0.06, 0.12)]]).is_ok());
    // Without the experiment none of that applies.
    assert!(facts("compare", "metric = \"front\"\ngravity = 9.8", &squat).is_ok());
    // No water stands above the 0.12 m walls: a level there finds no front.
    assert!(facts("compare", "metric = \"front\"\nlevel = 0.119", &two()).is_ok());
    let c = facts("compare", "metric = \"front\"\nlevel = 0.12", &two()).unwrap_err();
    assert_eq!(
        (c.path.as_str(), keys(&c)),
        ("level", vec!["stages.dambreak.tank"])
    );
    // Frames are compared one by one: every variant needs the same times.
    let mut longer = two();
    longer[0][1].scene.as_mut().unwrap().duration = 0.2;
    let c = facts("compare", "metric = \"front\"", &longer).unwrap_err();
    assert_eq!(c.path, "inputs");
    assert!(c.message.contains("17 frames over 0.2 s"), "{}", c.message);
}

#[test]
fn compare_section_and_heights_check_the_variants() {
    let fine = db(scene("wave[l0=0.01]"), 1.0);
    let mut short = scene("wave[l0=0.02]");
    short.tank[0] = 0.5;
    let short = db(short, 1.0);
    let section = |x: f64| format!("metric = \"section\"\nsection = {x}");
    assert!(
        facts(
            "compare",
            &section(0.5),
            &[vec![fine.clone(), short.clone()]]
        )
        .is_ok()
    );
    let c = facts(
        "compare",
        &section(0.55),
        &[vec![fine.clone(), short.clone()]],
    )
    .unwrap_err();
    assert_eq!(c.path, "section");
    assert!(c.message.contains("[0, 0.5]"), "{}", c.message);
    assert_eq!(keys(&c), ["stages.simulate.tank", "stages.grid.cell"]);
    let mut three = fine.clone();
    three.members = Some(3);
    let heights = "metric = \"heights\"";
    assert!(facts("compare", heights, &[vec![fine.clone(), short]]).is_ok());
    let c = facts("compare", heights, &[vec![fine, three]]).unwrap_err();
    assert!(c.message.contains("(2 and 3)"), "{}", c.message);
}

/// Runs kind `k` on `inputs` as the engine would, for the runtime half of the agreement
/// tests: the checks when a node runs stay as a second line of defence.
fn run_kind(
    k: &str,
    toml: &str,
    inputs: &[Vec<std::sync::Arc<crate::stages::Output>>],
) -> Result<crate::stages::Output, crate::stages::StageError> {
    let kind = kind(k).unwrap();
    let params = kind.check(&toml::from_str(toml).unwrap()).unwrap();
    let node = meta(k);
    let up = meta("up");
    let ctx = crate::stages::Ctx {
        node: &node,
        inputs: inputs
            .iter()
            .map(|p| p.iter().map(|_| &up).collect())
            .collect(),
        progress: &|_, _| {},
        upstream_seconds: &|_| None,
        aux: &crate::node::NoAux,
        upstream: &crate::stages::Decoded(inputs),
    };
    kind.run(&ctx, &params, inputs)
}

/// The plan-time rule for a too coarse grid is the rule `grid` applies when it runs, on a
/// real simulation's tank (0.3 × 0.12 m, l0 = 0.02: at most 6 l0).
#[test]
fn plan_and_run_agree_on_the_coarsest_grid() {
    use crate::mps::Scene;
    use crate::stages::Output;
    use std::sync::Arc;
    let text = "l0 = 0.02\nduration = 0.004\nframes = 1\ntank = { length = 0.3, height = 0.12 }\n\
                column = { width = 0.06, height = 0.06 }\nstill_water = { depth = 0.0 }";
    let scene: Scene = toml::from_str(text).unwrap();
    let sim = crate::mps::simulate(&scene, &|_| {}).unwrap();
    let f = facts("simulate", text, &[]).unwrap();
    let input = vec![vec![Arc::new(Output::Simulation(Box::new(sim)))]];
    for cell in [1.0, 5.9, 6.0, 6.01, 7.0, 20.0] {
        let params = format!("cell = {cell}");
        let plan = facts("grid", &params, &[vec![f.clone()]]);
        let run = run_kind("grid", &params, &input);
        assert_eq!(plan.is_ok(), run.is_ok(), "cell {cell}: {plan:?}");
        if let (Ok(plan), Ok(Output::Density(d))) = (plan, run) {
            assert_eq!(plan.grid.unwrap().grid, d.fields.grid, "cell {cell}");
        }
    }
}

/// `select` still refuses a section outside the grid when it runs (a database reached it
/// without facts, e.g. from another build of the graph).
#[test]
fn select_still_refuses_a_section_outside_the_grid_when_it_runs() {
    use crate::stages::Output;
    use std::sync::Arc;
    let g = grid_of(&scene("simulate"), 1.0, "grid").grid;
    let database = blank_database(g);
    let input = vec![vec![Arc::new(Output::Database(Box::new(database)))]];
    let target = "target = { preset = \"flat\", height = 0.1 }";
    assert!(run_kind("select", &format!("section = 0.6\n{target}"), &input).is_ok());
    let e = run_kind("select", &format!("section = 0.61\n{target}"), &input).unwrap_err();
    assert!(
        e.0.contains("outside the grid") && e.0.contains("stages.select.section"),
        "{}",
        e.0
    );
}
