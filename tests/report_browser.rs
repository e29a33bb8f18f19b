//! The run report (`report.html`) of the tiny pipeline opened from disk in a real headless
//! Chromium: nothing fails to load, every picture shows at the size its tag declares, every
//! link leads to a file of the output directory, the metrics table has a row per variant and
//! each variant has its section. Full-page screenshots go to `target/report-screenshots/` for
//! a person to look at.
//!
//! Ignored by `cargo test`: it needs Debian's `chromium` and `chromium-driver`, which
//! `.ci/run` installs before running it with `--ignored`.

mod common;

use std::path::{Path, PathBuf};
use std::time::Duration;

use common::webdriver::Browser;
use common::{Env, TINY};
use serde_json::{Value, json};

const WAIT: Duration = Duration::from_secs(60);
const WIDTH: u32 = 1280;

fn shots() -> PathBuf {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("target/report-screenshots");
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

/// The file a `file://` URL names.
fn file_of(url: &str) -> PathBuf {
    let path = url
        .strip_prefix("file://")
        .unwrap_or_else(|| panic!("{url} is not a file"));
    let path = path.split(['#', '?']).next().unwrap();
    let bytes = path.as_bytes();
    let mut out = Vec::new();
    let mut i = 0;
    while i < bytes.len() {
        if bytes[i] == b'%' && i + 2 < bytes.len() {
            let hex = std::str::from_utf8(&bytes[i + 1..i + 3]).unwrap();
            out.push(u8::from_str_radix(hex, 16).unwrap());
            i += 3;
        } else {
            out.push(bytes[i]);
            i += 1;
        }
    }
    PathBuf::from(String::from_utf8(out).unwrap())
}

/// Errors the browser logged for the page (failed loads are among them).
fn errors(b: &Browser) -> Vec<String> {
    b.console()
        .into_iter()
        .filter(|(level, _)| level == "SEVERE")
        .map(|(_, m)| m)
        .collect()
}

/// Checks the report at `report` against an output directory with `variants` (their
/// directories, in the pipeline's order) and `csv_rows` rows in `summary/metrics.csv`;
/// saves `<name>.png` (as it opens) and `<name>-open.png` (every fold opened).
fn check_report(report: &Path, variants: &[&str], name: &str) {
    let out = report.parent().unwrap();
    let b = Browser::start(WIDTH, 900);
    b.open(&format!("file://{}", report.display()));
    b.wait_for(
        "return document.readyState === 'complete'",
        "the page to load",
        WAIT,
    );
    assert_eq!(errors(&b), Vec::<String>::new(), "errors on load");

    // A document a browser and a screen reader read properly.
    let head = b.eval(
        "return [document.documentElement.lang, document.title, \
         !!document.querySelector('meta[name=viewport]'), document.scripts.length]",
        json!([]),
    );
    assert_eq!(head[0], json!("en"));
    assert!(
        head[1].as_str().unwrap().contains("wavedb report"),
        "{head}"
    );
    assert_eq!(head[2], json!(true), "a viewport meta tag");
    assert_eq!(head[3], json!(0), "no script");

    // The metrics table: a row per variant, the numbers of the CSV.
    let csv = std::fs::read_to_string(out.join("summary/metrics.csv")).unwrap();
    let csv_rows: Vec<&str> = csv.lines().skip(1).collect();
    assert_eq!(csv_rows.len(), variants.len(), "{csv}");
    let table = b.eval(
        "const t = document.querySelector('table#metrics'); if (!t) return null; \
         return {columns: t.querySelectorAll('thead th').length, \
                 rows: [...t.querySelectorAll('tbody tr')].map(r => \
                   [...r.children].map(c => c.title || c.textContent))};",
        json!([]),
    );
    assert_ne!(table, Value::Null, "a <table id=metrics>");
    let columns = csv.lines().next().unwrap().split(',').count();
    assert_eq!(table["columns"], json!(columns));
    let rows = table["rows"].as_array().unwrap();
    assert_eq!(rows.len(), variants.len());
    for (row, line) in rows.iter().zip(&csv_rows) {
        // Each number is shown rounded, with the CSV's exact text as its tooltip.
        let cells: Vec<&str> = line.split(',').collect();
        let shown: Vec<&str> = row
            .as_array()
            .unwrap()
            .iter()
            .map(|c| c.as_str().unwrap())
            .collect();
        assert_eq!(shown[1..], cells[1..], "row {line}");
    }

    // A section per variant, in order, with its selection plot, contact sheet and numbers.
    let sections = b.eval(
        "return [...document.querySelectorAll('section.variant')].map(s => ({id: s.id, \
           title: s.querySelector('h2').textContent, \
           imgs: [...s.querySelectorAll('img')].map(i => i.getAttribute('src')), \
           numbers: [...s.querySelectorAll('dl.numbers dd')].map(d => d.title), \
           links: [...s.querySelectorAll('a')].map(a => a.getAttribute('href'))}))",
        json!([]),
    );
    let sections = sections.as_array().unwrap();
    let ids: Vec<&str> = sections.iter().map(|s| s["id"].as_str().unwrap()).collect();
    let want: Vec<String> = variants.iter().map(|v| format!("v-{v}")).collect();
    assert_eq!(ids, want);
    for ((s, v), line) in sections.iter().zip(variants).zip(&csv_rows) {
        let imgs = s["imgs"].to_string();
        assert!(imgs.contains(&format!("{v}/selection.svg")), "{s}");
        assert!(
            imgs.contains(&format!("{v}/preview/contact_sheet.png")),
            "{s}"
        );
        let cells: Vec<&str> = line.split(',').collect();
        assert_eq!(
            s["numbers"],
            json!(cells[1..]),
            "the variant's row of metrics.csv"
        );
        let links = s["links"].to_string();
        assert!(links.contains(&format!("{v}/meshes/meshes.pvd")), "{s}");
        assert!(links.contains(&format!("{v}/meshes/water.usda")), "{s}");
        // The stage's per-frame layers and the collection's frames are not listed one by one.
        assert!(
            !links.contains("/meshes/usd/") && !links.contains(".vtp"),
            "{s}"
        );
        assert!(links.contains(&format!("\"{v}/meshes/\"")), "{s}");
        assert!(!s["title"].as_str().unwrap().contains('/'), "{s}");
    }
    let folded = b.eval(
        "return ['#database', '#members'].map(c => !!document.querySelector(c + ' details img'))",
        json!([]),
    );
    assert_eq!(
        folded,
        json!([true, true]),
        "the database and members, folded"
    );

    // Every picture: words for its alt text, lazy, its declared size its real one.
    let imgs = b.eval(
        "return [...document.images].map(i => [i.getAttribute('src'), i.alt, i.loading, \
           +i.getAttribute('width'), +i.getAttribute('height')])",
        json!([]),
    );
    let imgs = imgs.as_array().unwrap();
    assert!(imgs.len() >= 2 * variants.len() + 5, "{imgs:?}");
    for i in imgs {
        let src = i[0].as_str().unwrap();
        let alt = i[1].as_str().unwrap();
        assert!(
            !alt.is_empty() && alt != src && !alt.contains(".png") && !alt.contains(".svg"),
            "{i}"
        );
        assert_eq!(i[2], json!("lazy"), "{i}");
        let bytes = std::fs::read(out.join(src)).unwrap();
        let size = if src.ends_with(".svg") {
            // The root element's first line: `<svg xmlns=".." width="W" height="H" ..`.
            let text = String::from_utf8(bytes).unwrap();
            let root = text.lines().next().unwrap().to_string();
            let attr = |name: &str| -> u64 {
                let at = root.find(&format!(" {name}=\"")).unwrap() + name.len() + 3;
                root[at..].split('"').next().unwrap().parse().unwrap()
            };
            (attr("width"), attr("height"))
        } else {
            let be = |k: usize| u32::from_be_bytes(bytes[k..k + 4].try_into().unwrap());
            (be(16) as u64, be(20) as u64)
        };
        assert_eq!((i[3].as_u64(), i[4].as_u64()), (Some(size.0), Some(size.1)));
    }

    // As it opens: the folds closed.
    b.fit_viewport_to_page(WIDTH);
    b.wait_for(
        "return [...document.images].filter(i => i.checkVisibility()).every(i => i.complete)",
        "the visible pictures to load",
        WAIT,
    );
    std::fs::write(shots().join(format!("{name}.png")), b.screenshot()).unwrap();

    // Every fold open: every picture loads and is drawn at its declared size.
    b.eval(
        "document.querySelectorAll('details').forEach(d => d.open = true)",
        json!([]),
    );
    b.fit_viewport_to_page(WIDTH);
    b.wait_for(
        "return [...document.images].every(i => i.complete)",
        "every picture to load",
        WAIT,
    );
    let broken = b.eval(
        "return [...document.images].filter(i => !(i.naturalWidth > 0) || \
           i.naturalWidth !== +i.getAttribute('width') || \
           i.naturalHeight !== +i.getAttribute('height')).map(i => i.src)",
        json!([]),
    );
    assert_eq!(
        broken,
        json!([]),
        "pictures that did not load at their size"
    );
    std::fs::write(shots().join(format!("{name}-open.png")), b.screenshot()).unwrap();

    // Every link stays in the output directory and leads to something there; every anchor
    // to an element of the page; nothing came from anywhere else.
    let links = b.eval(
        "return [...document.querySelectorAll('a[href]')].map(a => [a.getAttribute('href'), a.href])",
        json!([]),
    );
    let links = links.as_array().unwrap();
    assert!(links.len() > imgs.len(), "{links:?}");
    for l in links {
        let (raw, abs) = (l[0].as_str().unwrap(), l[1].as_str().unwrap());
        if let Some(id) = raw.strip_prefix('#') {
            let found = b.eval(
                "return !!document.getElementById(arguments[0])",
                json!([id]),
            );
            assert_eq!(found, json!(true), "anchor {raw}");
            continue;
        }
        assert!(
            !raw.contains(':') && !raw.starts_with('/'),
            "relative: {raw}"
        );
        let file = file_of(abs);
        assert!(file.starts_with(out), "{raw} leaves the output directory");
        assert!(file.exists(), "{raw}: {} does not exist", file.display());
    }
    let foreign = b.eval(
        "return performance.getEntriesByType('resource').map(e => e.name).filter(n => !n.startsWith('file://'))",
        json!([]),
    );
    assert_eq!(foreign, json!([]));
    assert_eq!(
        errors(&b),
        Vec::<String>::new(),
        "errors with every fold open"
    );
}

#[test]
#[ignore = "needs chromium and chromium-driver (.ci/run installs them)"]
fn the_report_opens_from_disk_whole_with_a_table_and_a_section_per_variant() {
    let env = Env::new(TINY);
    env.run_ok(&[]);
    let report = env.dir.path().join("out/tiny/report.html");
    check_report(&report, &["alpha-1", "alpha-0.4"], "report");
}
