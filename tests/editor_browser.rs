//! The editor's page in a real headless Chromium, driven through WebDriver: load it, drag a
//! target point, see the selection plot and the 3D view change, check that the members shown
//! are the batch result for the target drawn, scrub the time slider, save. Screenshots go to
//! `target/editor-screenshots/` for a person to look at.
//!
//! Ignored by `cargo test`: it needs Debian's `chromium` and `chromium-driver`, which
//! `.ci/run` installs before running it with `--ignored`.

mod common;

use std::time::Duration;

use common::http::Editor;
use common::webdriver::{Browser, changed_pixels};
use common::{Env, TINY};
use serde_json::{Value, json};

const WAIT: Duration = Duration::from_secs(60);

fn shots() -> std::path::PathBuf {
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("target/editor-screenshots");
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

/// The element's rectangle in viewport pixels.
fn rect(b: &Browser, css: &str) -> (usize, usize, usize, usize) {
    let r = b.eval(
        "const r = document.querySelector(arguments[0]).getBoundingClientRect(); return [r.x, r.y, r.width, r.height];",
        json!([css]),
    );
    let v: Vec<usize> = r
        .as_array()
        .unwrap()
        .iter()
        .map(|x| x.as_f64().unwrap().max(0.0) as usize)
        .collect();
    (v[0], v[1], v[2], v[3])
}

#[test]
#[ignore = "needs chromium and chromium-driver (.ci/run installs them)"]
fn the_page_edits_draws_scrubs_and_saves_as_the_batch_path_does() {
    let env = Env::new(TINY);
    let ed = Editor::start(&env, &["--variant", "alpha=0.4"]);
    let b = Browser::start(1400, 900);
    b.open(&format!("http://{}/?token={}", ed.addr, ed.token));
    b.wait_for(
        "return window.wavedbTest && window.wavedbTest.ready",
        "the page to be ready",
        WAIT,
    );
    let errors = b.eval("return window.wavedbTest.errors", json!([]));
    assert_eq!(errors, json!([]), "the page shows no error on load");
    let title = b.eval("return document.body.innerText", json!([]));
    assert!(
        title.as_str().unwrap().contains("select[alpha=0.4]"),
        "the page names the variant"
    );
    let before = b.screenshot();
    std::fs::write(shots().join("1-loaded.png"), &before).unwrap();

    // Drag the second target point up.
    let draws = b.eval("return window.wavedbTest.drawn.meshDraws", json!([]));
    let handles = b.eval("return window.wavedbTest.handles()", json!([]));
    let h = &handles.as_array().unwrap()[1];
    let (x, y) = (h["x"].as_f64().unwrap(), h["y"].as_f64().unwrap());
    b.drag((x, y), (x, y - 60.0), 8);
    b.wait_for(
        &format!(
            "const t = window.wavedbTest; return t.latencies.length > 0 && t.drawn.meshDraws > {draws}"
        ),
        "the drag's mesh to be drawn",
        WAIT,
    );
    let after = b.screenshot();
    std::fs::write(shots().join("2-dragged.png"), &after).unwrap();
    let plot = changed_pixels(&before, &after, rect(&b, "#section-canvas"));
    let view = changed_pixels(&before, &after, rect(&b, "#view3d"));
    assert!(plot > 200, "the selection plot changed ({plot} pixels)");
    assert!(view > 200, "the 3D view changed ({view} pixels)");

    // The members the page shows are what the batch path selects for the target it drew.
    let state = ed.get("/api/state").json();
    let target = &state["params"]["target"];
    assert!(
        target.get("points").is_some(),
        "the drag made a points target: {target}"
    );
    let drawn = b.eval("return window.wavedbTest.drawn", json!([]));
    assert_eq!(drawn["selectionDigest"], state["digest"]);
    let points = serde_json::to_string(&target["points"]).unwrap();
    env.wavedb_ok(&[
        "export",
        "p.toml",
        "select",
        "--format",
        "json",
        "--out",
        "batch.json",
        "--set",
        "stages.select.alpha=0.4",
        "--set",
        &format!("stages.select.target={{ points = {points} }}"),
    ]);
    let batch: Value =
        serde_json::from_slice(&std::fs::read(env.dir.path().join("batch.json")).unwrap()).unwrap();
    let ids = batch["member_ids"].as_array().unwrap();
    let want: Vec<Value> = batch["slices"]
        .as_array()
        .unwrap()
        .iter()
        .map(|s| ids[s["member"].as_u64().unwrap() as usize].clone())
        .collect();
    assert_eq!(drawn["members"], Value::Array(want));

    // Scrub: every frame once (fetched), then back to one already fetched.
    let frames = state["frames"].as_array().unwrap().len();
    for k in (0..frames).rev() {
        b.set_range("#time", k);
        b.wait_for(
            &format!(
                "return window.wavedbTest.drawn.meshFrame === {}",
                state["frames"][k]
            ),
            "the scrubbed frame to be drawn",
            WAIT,
        );
    }
    b.set_range("#time", frames - 1);
    let switches = b.wait_for(
        "return window.wavedbTest.frameSwitches.length",
        "a cached frame switch",
        WAIT,
    );
    assert!(switches.as_u64().unwrap() >= 1);
    std::fs::write(shots().join("3-scrubbed.png"), b.screenshot()).unwrap();

    // Leaving the page with unsaved edits asks first; once saved, it does not.
    let asks = "const e = new Event('beforeunload', {cancelable: true}); window.dispatchEvent(e); return e.defaultPrevented;";
    assert_eq!(b.eval(asks, json!([])), json!(true));
    // Save, and the pipeline file reproduces what the page showed.
    b.click("#save");
    b.wait_for(
        "return document.querySelector('#status').innerText.includes('saved')",
        "the save to be confirmed",
        WAIT,
    );
    assert_eq!(b.eval(asks, json!([])), json!(false));
    let text = std::fs::read_to_string(env.dir.path().join("p.toml")).unwrap();
    assert!(
        text.starts_with("# A small but complete pipeline"),
        "comments stay"
    );
    assert!(text.contains("target = { points = "), "{text}");
    let nodes = env.run_ok(&[]);
    let node = nodes.iter().find(|n| n.id == "select[alpha=0.4]").unwrap();
    assert_eq!(node.status, "hit");
    assert_eq!(
        node.digest.as_ref(),
        state["digest"].as_str().map(str::to_string).as_ref()
    );
    assert_eq!(
        b.eval("return window.wavedbTest.errors", json!([])),
        json!([])
    );
    drop(b);
    assert_eq!(ed.terminate(), Some(0));
}
