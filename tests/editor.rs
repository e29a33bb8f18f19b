//! `wavedb edit` through its HTTP interface (docs/editor.md): what it answers equals what the
//! batch commands give for the same values, saving reproduces the edit, and the server refuses
//! what it must and survives what it is sent.

mod common;

use std::sync::atomic::{AtomicU64, Ordering};

use common::http::{Editor, exchange};
use common::{Env, TINY};

/// The edit the tests make, as a request body and as the `--set`s of the batch commands.
const EDIT: &str = r#"{"seq": 1, "alpha": 0.55, "method": "optimal",
    "target": {"points": [[0.0, 0.05], [0.15, 0.09], [0.3, 0.07]]}}"#;
const EDIT_SETS: [&str; 6] = [
    "--set",
    "stages.select.alpha=0.55",
    "--set",
    "stages.select.method=optimal",
    "--set",
    "stages.select.target={ points = [[0.0, 0.05], [0.15, 0.09], [0.3, 0.07]] }",
];

fn args<'a>(head: &[&'a str], tail: &[&'a str]) -> Vec<&'a str> {
    head.iter().chain(tail).copied().collect()
}

/// The action entries in the cache (one per stored node).
fn entries(env: &Env) -> usize {
    let root = env.dir.path().join("cache/actions");
    std::fs::read_dir(root)
        .map(|rd| {
            rd.flatten()
                .map(|d| std::fs::read_dir(d.path()).map_or(0, |f| f.count()))
                .sum()
        })
        .unwrap_or(0)
}

#[test]
fn the_editor_answers_what_export_and_run_give_for_the_same_values() {
    let env = Env::new(TINY);
    let ed = Editor::start(&env, &["--variant", "alpha=0.4"]);
    let state = ed.get("/api/state").json();
    assert_eq!(state["node"], "select[alpha=0.4]");
    assert_eq!(state["variants"].as_array().unwrap().len(), 2);
    assert_eq!(state["params"]["alpha"], 0.4);
    let frames = state["frames"].as_array().unwrap().len();
    assert_eq!(frames, 7);

    let sel = ed.post("/api/select", EDIT);
    assert_eq!(sel.status, 200, "{}", String::from_utf8_lossy(&sel.body));
    assert_eq!(sel.header("X-Wavedb-Cache"), Some("ran"));
    let digest = sel.header("X-Wavedb-Digest").unwrap().to_string();

    env.wavedb_ok(&args(
        &[
            "export", "p.toml", "select", "--format", "json", "--out", "sel.json",
        ],
        &EDIT_SETS,
    ));
    let exported = std::fs::read(env.dir.path().join("sel.json")).unwrap();
    assert_eq!(
        String::from_utf8_lossy(&sel.body),
        String::from_utf8_lossy(&exported)
    );

    // The batch run finds the editor's selection in the cache and meshes the same bytes.
    let out = env.wavedb_ok(&args(&["run", "p.toml", "--json"], &EDIT_SETS));
    let nodes = common::parse_nodes(&out.stdout);
    let select = nodes.iter().find(|n| n.stage == "select").unwrap();
    assert_eq!(
        select.status, "hit",
        "the editor stored the node under the batch key"
    );
    assert_eq!(select.digest.as_deref(), Some(digest.as_str()));
    for f in [0, 3, 6] {
        let ply = ed.get(&format!("/api/mesh?frame={f}&format=ply&digest={digest}"));
        assert_eq!(ply.status, 200);
        let batch = std::fs::read(
            env.dir
                .path()
                .join(format!("out/tiny/default/meshes/frame_{f:04}.ply")),
        )
        .unwrap();
        assert!(ply.body == batch, "frame {f}: the PLY bytes differ");
        // The page's layout holds the same mesh.
        let bin = ed.get(&format!("/api/mesh?frame={f}"));
        let mesh = wavedb::mesh::ply::read(&batch).unwrap();
        assert_eq!(
            bin.body.len(),
            24 + 24 * mesh.vertex_count() + 12 * mesh.triangle_count()
        );
        assert_eq!(&bin.body[..4], b"WDBM");
        let v = u32::from_le_bytes(bin.body[12..16].try_into().unwrap()) as usize;
        assert_eq!(v, mesh.vertex_count());
        let x0 = f32::from_le_bytes(bin.body[24..28].try_into().unwrap());
        assert_eq!(x0, mesh.positions[0]);
    }

    // Returning to an earlier edit reads it from the cache.
    let back = ed.post(
        "/api/select",
        r#"{"seq": 2, "alpha": 0.4, "method": "greedy",
        "target": {"points": [[0.0, 0.06], [0.3, 0.1]]}}"#,
    );
    assert_eq!(back.header("X-Wavedb-Cache"), Some("hit"));
    assert_eq!(back.header("X-Wavedb-Digest"), state["digest"].as_str());
    assert_eq!(ed.terminate(), Some(0));
    env.wavedb_ok(&["cache", "verify"]);
}

#[test]
fn saving_keeps_the_file_and_a_run_of_it_reproduces_the_edit() {
    let env = Env::new(TINY);
    let ed = Editor::start(&env, &["--variant", "alpha=0.4"]);
    let sel = ed.post("/api/select", EDIT);
    let digest = sel.header("X-Wavedb-Digest").unwrap().to_string();
    assert_eq!(ed.get("/api/state").json()["dirty"], true);
    let ply = ed
        .get(&format!("/api/mesh?frame=4&format=ply&digest={digest}"))
        .body;

    // A copy first: the pipeline file stays as it was.
    let copy = env.dir.path().join("copy.toml");
    let ed2 = Editor::start(&env, &["--variant", "alpha=0.4", "--save-to", "copy.toml"]);
    ed2.post("/api/select", EDIT);
    let saved = ed2.post("/api/save", "");
    assert_eq!(saved.status, 200, "{}", saved.error());
    assert_eq!(
        std::fs::read_to_string(env.dir.path().join("p.toml")).unwrap(),
        TINY
    );
    assert!(copy.is_file());
    drop(ed2);

    let saved = ed.post("/api/save", "{}");
    assert_eq!(saved.status, 200, "{}", saved.error());
    assert_eq!(saved.json()["node"], "select[alpha=0.55]");
    assert_eq!(ed.get("/api/state").json()["dirty"], false);
    let text = std::fs::read_to_string(env.dir.path().join("p.toml")).unwrap();
    // Only the edited values changed: every other line, comments included, is as it was.
    let expect = TINY
        .replace(
            "target = { points = [[0.0, 0.06], [0.3, 0.1]] }",
            "target = { points = [[0.0, 0.05], [0.15, 0.09], [0.3, 0.07]] }",
        )
        .replace(
            "alpha = { sweep = [1.0, 0.4] }",
            "alpha = { sweep = [1.0, 0.55] }\nmethod = \"optimal\"",
        );
    assert_eq!(text, expect);
    assert_eq!(std::fs::read_to_string(&copy).unwrap(), expect);

    let nodes = env.run_ok(&[]);
    let node = nodes.iter().find(|n| n.id == "select[alpha=0.55]").unwrap();
    assert_eq!(node.status, "hit");
    assert_eq!(node.digest.as_deref(), Some(digest.as_str()));
    let batch = std::fs::read(
        env.dir
            .path()
            .join("out/tiny/alpha-0.55/meshes/frame_0004.ply"),
    )
    .unwrap();
    assert!(
        ply == batch,
        "the saved pipeline's mesh differs from the editor's"
    );
    // The other variant is untouched.
    assert!(nodes.iter().any(|n| n.id == "select[alpha=1]"));
}

#[test]
fn requests_need_the_token_and_this_servers_host_and_origin() {
    let env = Env::new(TINY);
    let ed = Editor::start(&env, &[]);
    let raw = |head: String| {
        exchange(
            &ed.addr,
            format!("{head}Connection: close\r\n\r\n").as_bytes(),
        )
        .unwrap()
    };
    let host = format!("Host: {}\r\n", ed.addr);
    let t = &ed.token;
    let cases: Vec<(String, u16)> = vec![
        (format!("GET /api/state HTTP/1.1\r\n{host}"), 403),
        (
            format!("GET /api/state?token=wrong HTTP/1.1\r\n{host}"),
            403,
        ),
        (
            format!("GET /api/state HTTP/1.1\r\n{host}Authorization: Bearer x{t}\r\n"),
            403,
        ),
        (format!("GET /api/state?token={t} HTTP/1.1\r\n{host}"), 200),
        (format!("GET /?token={t} HTTP/1.1\r\n{host}"), 200),
        (
            format!("GET /api/state HTTP/1.1\r\n{host}Authorization: Bearer {t}\r\n"),
            200,
        ),
        (
            format!(
                "GET /api/state?token={t} HTTP/1.1\r\nHost: localhost:{}\r\n",
                ed.port()
            ),
            200,
        ),
        (
            format!(
                "GET /api/state?token={t} HTTP/1.1\r\nHost: evil.example:{}\r\n",
                ed.port()
            ),
            403,
        ),
        (
            format!("GET /api/state?token={t} HTTP/1.1\r\nHost: 127.0.0.1:1\r\n"),
            403,
        ),
        (format!("GET /api/state?token={t} HTTP/1.0\r\n"), 403),
        (
            format!(
                "GET /api/state?token={t} HTTP/1.1\r\n{host}Origin: http://{}\r\n",
                ed.addr
            ),
            200,
        ),
        (
            format!("GET /api/state?token={t} HTTP/1.1\r\n{host}Origin: http://evil.example\r\n"),
            403,
        ),
        (
            format!("GET /api/state?token={t} HTTP/1.1\r\n{host}Origin: null\r\n"),
            403,
        ),
        (
            format!(
                "POST /api/save?token={t} HTTP/1.1\r\n{host}Origin: https://evil.example\r\nContent-Length: 0\r\n"
            ),
            403,
        ),
        // The scheme's name in any case.
        (
            format!("GET /api/state HTTP/1.1\r\n{host}Authorization: bearer {t}\r\n"),
            200,
        ),
        // Every token carried must be right, in either place.
        (
            format!("GET /api/state?token={t} HTTP/1.1\r\n{host}Authorization: Bearer x\r\n"),
            403,
        ),
        (
            format!("GET /api/state?token=x HTTP/1.1\r\n{host}Authorization: Bearer {t}\r\n"),
            403,
        ),
        (
            format!("GET /api/state?token={t}&token=x HTTP/1.1\r\n{host}"),
            403,
        ),
        // A second Host or Origin could name another server than the one checked.
        (
            format!("GET /api/state?token={t} HTTP/1.1\r\n{host}Host: evil.example\r\n"),
            400,
        ),
        (
            format!(
                "GET /api/state?token={t} HTTP/1.1\r\n{host}Origin: http://{}\r\nOrigin: http://evil.example\r\n",
                ed.addr
            ),
            400,
        ),
    ];
    for (head, want) in cases {
        let r = raw(head.clone());
        assert_eq!(
            r.status,
            want,
            "{head}: {}",
            String::from_utf8_lossy(&r.body)
        );
    }
    // The page loads nothing from elsewhere and allows only its own script and style.
    let page = ed.get("/");
    let csp = page.header("Content-Security-Policy").unwrap();
    assert!(
        csp.starts_with("default-src 'none'; script-src 'nonce-"),
        "{csp}"
    );
    let html = String::from_utf8_lossy(&page.body);
    assert!(
        !html.contains("http://") && !html.contains("https://"),
        "the page names no other site"
    );
    assert!(!html.contains("{{"), "every placeholder is filled");
    // The refused save wrote nothing.
    assert_eq!(
        std::fs::read_to_string(env.dir.path().join("p.toml")).unwrap(),
        TINY
    );
}

#[test]
fn bad_values_get_the_command_lines_message_and_change_nothing() {
    let env = Env::new(TINY);
    let ed = Editor::start(&env, &["--variant", "alpha=0.4"]);
    let before = ed.get("/api/state").json();
    let stored = entries(&env);
    let many: Vec<String> = (0..10_001)
        .map(|i| format!("[{}, 0.1]", i as f64 * 1e-5))
        .collect();
    let many = format!(r#"{{"target": {{"points": [{}]}}}}"#, many.join(","));
    // (body, status, a part of the message)
    let cases: Vec<(String, u16, &str)> = vec![
        (
            r#"{"alpha": 1.5}"#.into(),
            400,
            "must be a finite number in [0, 1], got 1.5",
        ),
        (r#"{"alpha": -0.1}"#.into(), 400, "in [0, 1]"),
        (r#"{"alpha": NaN}"#.into(), 400, "not valid JSON"),
        (r#"{"alpha": 1e999}"#.into(), 400, "not valid JSON"),
        (r#"{"alpha": "nan"}"#.into(), 400, "alpha"),
        (r#"{"alpha": null}"#.into(), 400, "null is not a value"),
        (r#"{"target": {"points": []}}"#.into(), 400, "at least one"),
        (
            r#"{"target": {"points": [[0.2, 0.1], [0.1, 0.1]]}}"#.into(),
            400,
            "increase strictly",
        ),
        (
            r#"{"target": {"points": [[0.2, 0.1, 3]]}}"#.into(),
            400,
            "target",
        ),
        (r#"{"target": {"preset": "wave"}}"#.into(), 400, "preset"),
        (many, 400, "more than the 10000 accepted"),
        (r#"{"slices": 0}"#.into(), 400, "between 1 and 10000"),
        (r#"{"slices": 20000}"#.into(), 400, "between 1 and 10000"),
        (r#"{"slices": 2.5}"#.into(), 400, "slices"),
        (r#"{"fixed_slice": 9}"#.into(), 400, "less than slices"),
        (
            r#"{"section": 99.0}"#.into(),
            400,
            "outside the database's grid",
        ),
        (r#"{"method": "fast"}"#.into(), 400, "method"),
        (r#"{"align": 3}"#.into(), 400, "align"),
        (r#"{"width": 2.0}"#.into(), 400, "unknown key `width`"),
        (r#"{"seq": -1}"#.into(), 400, "seq must be"),
        // Past the largest whole number the page's script holds exactly, the page could
        // never send a later edit.
        (
            r#"{"seq": 9007199254740992}"#.into(),
            400,
            "from 0 to 9007199254740991",
        ),
        (
            r#"{"alpha": {"sweep": [0.2, 0.4]}}"#.into(),
            400,
            "stages.select.alpha: an edit sets one value, not a sweep",
        ),
        (
            r#"{"alpha": {"from": 0.1, "to": 0.9, "count": 10000}}"#.into(),
            400,
            "not a sweep",
        ),
        (
            r#"{"target": {"points": [[0.0, {"sweep": [0.1, 0.2]}], [0.1, 0.1]]}}"#.into(),
            400,
            "stages.select.target: an edit sets one value, not a sweep",
        ),
        (
            format!(
                r#"{{"target": {{"points": {}1{}}}}}"#,
                "[".repeat(100),
                "]".repeat(100)
            ),
            400,
            "stages.select.target: the value cannot be read back from a pipeline file",
        ),
        (
            r#"{"target": {"points": [[0.0, 1e308], [0.1, 0.2]]}}"#.into(),
            400,
            "heights are in metres, within ±1000 m",
        ),
        (
            format!(r#"{{"method": "{}"}}"#, "x".repeat(900_000)),
            400,
            "(the message's first 2000 of 900078 bytes)",
        ),
        (r#"[1, 2]"#.into(), 400, "must be a JSON object"),
        ("alpha=0.5".into(), 400, "not valid JSON"),
        (String::new(), 400, "not valid JSON"),
        ("x".repeat((1 << 20) + 1), 413, "over 1048576 bytes"),
    ];
    for (body, status, part) in &cases {
        let r = ed.post("/api/select", body);
        let shown: String = body.chars().take(60).collect();
        assert_eq!(r.status, *status, "{shown}: {}", r.error());
        assert!(r.error().contains(part), "{shown}: {}", r.error());
    }
    // The message is the command line's, word for word.
    for set in [
        "stages.select.alpha=1.5",
        "stages.select.slices=0",
        "stages.select.section=99.0",
    ] {
        // The editor edits `select[alpha=0.4]`: the command line with that α set.
        let cli = env.wavedb_refused(&[
            "plan",
            "p.toml",
            "--set",
            "stages.select.alpha=0.4",
            "--set",
            set,
        ]);
        let value = set.split_once('=').unwrap();
        let key = value.0.rsplit('.').next().unwrap();
        let r = ed.post("/api/select", &format!(r#"{{"{key}": {}}}"#, value.1));
        assert_eq!(format!("error: {}\n", r.error()), cli, "{set}");
    }
    let mesh_cases = [
        ("/api/mesh?frame=7", 400, "meshes 7 frames, 0..=6"),
        ("/api/mesh?frame=-1", 400, "whole number"),
        ("/api/mesh?frame=abc", 400, "whole number"),
        ("/api/mesh", 400, "needs frame"),
        ("/api/mesh?frame=1&format=stl", 400, "give bin"),
        ("/api/mesh?frame=1&digest=00", 404, "no recent selection"),
        (
            "/api/mesh?frame=1&colour=red",
            400,
            "unknown query parameter",
        ),
        ("/api/mesh?frame=1&frame=2", 400, "`frame` is given twice"),
        (
            "/api/mesh?frame=1&seq=9007199254740992",
            400,
            "from 0 to 9007199254740991",
        ),
    ];
    for (path, status, part) in mesh_cases {
        let r = ed.get(path);
        assert_eq!(r.status, status, "{path}: {}", r.error());
        assert!(r.error().contains(part), "{path}: {}", r.error());
    }
    let wrong = ed.get("/api/select");
    assert_eq!(
        (wrong.status, wrong.header("Allow")),
        (405, Some("POST")),
        "{}",
        wrong.error()
    );
    assert_eq!(ed.post("/api/state", "{}").status, 405);
    assert_eq!(ed.get("/api/nothing").status, 404);
    assert_eq!(
        ed.get("/api/state").json(),
        before,
        "no refused edit was applied"
    );
    assert_eq!(entries(&env), stored, "no refused edit stored anything");
}

/// Every edit runs the database's nodes again; the session takes the keys it has seen as
/// hits without reading the store. With the database's entries gone from the cache (a `gc`
/// by another process, say), edits go on, nothing is simulated again, and the selections
/// are the ones the store had.
#[test]
fn later_edits_do_not_read_the_databases_entries_again() {
    let env = Env::new(TINY);
    let ed = Editor::start(&env, &[]);
    let first = ed.post("/api/select", r#"{"seq": 1, "alpha": 0.5}"#);
    assert_eq!(first.status, 200, "{}", first.error());
    let actions = env.dir.path().join("cache/actions");
    let before = entries(&env);
    std::fs::remove_dir_all(&actions).unwrap();
    let again = ed.post("/api/select", r#"{"seq": 2, "alpha": 0.5}"#);
    assert_eq!(again.status, 200, "{}", again.error());
    assert_eq!(again.header("X-Wavedb-Cache"), Some("hit"));
    assert_eq!(
        again.header("X-Wavedb-Digest"),
        first.header("X-Wavedb-Digest")
    );
    let new = ed.post("/api/select", r#"{"seq": 3, "alpha": 0.45}"#);
    assert_eq!(new.status, 200, "{}", new.error());
    assert_eq!(new.header("X-Wavedb-Cache"), Some("ran"));
    // Only the new selection was stored: no simulation, grid or feature ran again.
    assert_eq!(entries(&env), 1, "of {before} entries before");
    assert_eq!(ed.terminate(), Some(0));
}

#[test]
fn a_stale_edit_never_replaces_a_newer_one() {
    let env = Env::new(TINY);
    let ed = Editor::start(&env, &[]);
    assert_eq!(
        ed.post("/api/select", r#"{"seq": 5, "alpha": 0.5}"#).status,
        200
    );
    let old = ed.post("/api/select", r#"{"seq": 3, "alpha": 0.9}"#);
    assert_eq!(old.status, 409, "{}", old.error());
    let state = ed.get("/api/state").json();
    assert_eq!(
        (state["seq"].as_u64(), state["params"]["alpha"].as_f64()),
        (Some(5), Some(0.5))
    );
    assert_eq!(ed.get("/api/mesh?frame=2&seq=4").status, 409);
    assert_eq!(ed.get("/api/mesh?frame=2&seq=5").status, 200);

    // Concurrent edits and meshes: every answer is an edit, a mesh or a refusal of a stale
    // request, and the edit left standing is the newest one that was accepted.
    let next = AtomicU64::new(6);
    let accepted = std::sync::Mutex::new(Vec::new());
    std::thread::scope(|s| {
        for t in 0..6u64 {
            let (ed, next, accepted) = (&ed, &next, &accepted);
            s.spawn(move || {
                for k in 0..8u64 {
                    let seq = next.fetch_add(1, Ordering::SeqCst);
                    let alpha = ((t * 8 + k) % 10) as f64 / 10.0;
                    let r = ed.post(
                        "/api/select",
                        &format!(r#"{{"seq": {seq}, "alpha": {alpha}}}"#),
                    );
                    match r.status {
                        200 => accepted.lock().unwrap().push((seq, alpha)),
                        409 => {}
                        s => panic!("edit {seq}: status {s}: {}", r.error()),
                    }
                    let m = ed.get(&format!("/api/mesh?frame={}&seq={seq}", k % 7));
                    assert!(m.status == 200 || m.status == 409, "mesh: {}", m.status);
                }
            });
        }
    });
    let accepted = accepted.into_inner().unwrap();
    let newest = accepted.iter().max_by_key(|(s, _)| *s).unwrap();
    let state = ed.get("/api/state").json();
    assert_eq!(state["seq"].as_u64(), Some(newest.0));
    assert_eq!(state["params"]["alpha"].as_f64(), Some(newest.1));
    assert_eq!(ed.terminate(), Some(0));
    env.wavedb_ok(&["cache", "verify"]);
}

/// A small deterministic generator (xorshift64*), so a failure can be replayed.
struct Rng(u64);

impl Rng {
    fn next(&mut self) -> u64 {
        self.0 ^= self.0 >> 12;
        self.0 ^= self.0 << 25;
        self.0 ^= self.0 >> 27;
        self.0.wrapping_mul(0x2545_f491_4f6c_dd1d)
    }
    fn below(&mut self, n: usize) -> usize {
        (self.next() % n as u64) as usize
    }
    fn pick<'a>(&mut self, xs: &[&'a str]) -> &'a str {
        xs[self.below(xs.len())]
    }
}

#[test]
fn thousands_of_random_and_malformed_requests_leave_it_answering_and_the_cache_sound() {
    let env = Env::new(TINY);
    let ed = Editor::start(&env, &[]);
    let mut rng = Rng(0x9e37_79b9_7f4a_7c15);
    let keys = [
        "target",
        "alpha",
        "method",
        "align",
        "slices",
        "fixed_slice",
        "section",
        "seq",
        "x",
        "",
    ];
    let values = [
        "0",
        "1",
        "0.5",
        "-1",
        "1e308",
        "-0.0",
        "\"greedy\"",
        "\"optimal\"",
        "\"arrival\"",
        "\"none\"",
        "null",
        "true",
        "[]",
        "{}",
        "[[0.0, 0.1]]",
        "{\"points\": [[0.0, 0.1]]}",
        "{\"points\": [[0.1, 0.1], [0.0, 0.2]]}",
        "{\"preset\": \"flat\", \"height\": 0.08}",
        "{\"preset\": \"ramp\", \"from\": 0.05, \"to\": 0.1}",
        "\"\u{0}\"",
        "99999999999999999999",
        "3",
        "12",
        "0.25",
    ];
    let paths = [
        "/",
        "/api/state",
        "/api/select",
        "/api/mesh?frame=1",
        "/api/mesh?frame=99",
        "/api/mesh?frame=x&format=ply",
        "/api/save/..",
        "/%2e%2e/etc/passwd",
        "/api/mesh?frame=2&digest=zz",
    ];
    let mut answered = 0;
    for _ in 0..2500 {
        let kind = rng.below(10);
        let raw: Vec<u8> = match kind {
            // Random bytes.
            0 => (0..rng.below(300)).map(|_| rng.next() as u8).collect(),
            // A broken request line or headers.
            1 => format!(
                "{} {} HTTP/{}\r\nHost: {}\r\nContent-Length: {}\r\n\r\n",
                rng.pick(&["GET", "POST", "PUT", "DELETE", "G\0T", ""]),
                rng.pick(&paths),
                rng.pick(&["1.1", "1.0", "9", "x"]),
                ed.addr,
                rng.pick(&["5", "-1", "99999999999", "abc"]),
            )
            .into_bytes(),
            // A JSON edit with random keys and values, some well formed.
            _ => {
                let n = rng.below(4);
                let fields: Vec<String> = (0..n)
                    .map(|_| format!("\"{}\": {}", rng.pick(&keys), rng.pick(&values)))
                    .collect();
                let mut body = format!("{{{}}}", fields.join(", "));
                if rng.below(5) == 0 {
                    body.truncate(rng.below(body.len() + 1));
                }
                let (method, path) = if rng.below(4) == 0 {
                    (rng.pick(&["GET", "POST"]), rng.pick(&paths))
                } else {
                    ("POST", "/api/select")
                };
                format!(
                    "{method} {path} HTTP/1.1\r\nHost: {}\r\nAuthorization: Bearer {}\r\nConnection: close\r\nContent-Length: {}\r\n\r\n{body}",
                    ed.addr,
                    if rng.below(10) == 0 { "bad" } else { &ed.token },
                    body.len()
                )
                .into_bytes()
            }
        };
        if let Some(r) = exchange(&ed.addr, &raw) {
            answered += 1;
            assert!(
                r.status < 500,
                "a server error for {:?}: {}",
                String::from_utf8_lossy(&raw),
                String::from_utf8_lossy(&r.body)
            );
        }
    }
    assert!(answered > 2000, "{answered} answered");
    // Still answering, and correctly.
    let state = ed.get("/api/state");
    assert_eq!(state.status, 200);
    let r = ed.post(
        "/api/select",
        r#"{"alpha": 0.3, "target": {"points": [[0.0, 0.07]]}}"#,
    );
    assert_eq!(r.status, 200, "{}", r.error());
    assert_eq!(ed.get("/api/mesh?frame=3").status, 200);
    assert_eq!(ed.terminate(), Some(0));
    env.wavedb_ok(&["cache", "verify"]);
    env.wavedb_ok(&["run", "p.toml"]);
}

#[test]
fn a_variant_it_does_not_have_and_a_pipeline_without_select_are_refused() {
    let env = Env::new(TINY);
    let err = env.wavedb_refused(&["edit", "p.toml", "--no-open", "--variant", "alpha=0.3"]);
    assert!(err.contains("alpha=1; alpha=0.4"), "{err}");
    let cut = TINY.split("[stages.select]").next().unwrap();
    std::fs::write(env.dir.path().join("q.toml"), cut).unwrap();
    let err = env.wavedb_refused(&["edit", "q.toml", "--no-open"]);
    assert!(err.contains("has no `select` stage"), "{err}");
    assert!(
        !env.dir.path().join("cache").exists(),
        "a refusal computes nothing"
    );
}

/// A database of 13 members edited with 2 slices, without passing through the members between
/// them: the session decodes only the distance fields its frames use (member 0 and the
/// slices' members; at most four selections' worth,
/// unit test `recent_keeps_the_most_recently_used`), and a field whose blob another process
/// removed is made again, giving the same mesh.
#[test]
fn the_editor_holds_only_the_distance_fields_its_frames_use() {
    let heights = "height = { from = 0.1, to = 0.16, count = 13 }";
    // The slices' members only: passing through the members between them would decode
    // those too (which, is the unit test `the_members_between_two_slices_play_at_interpolated_shifts`).
    let src = TINY
        .replace("height = { sweep = [0.1, 0.14] }", heights)
        .replace("slices = 4", "slices = 2")
        .replace("z_cells = 2", "z_cells = 2\nthrough = \"none\"");
    assert!(
        src.contains(heights) && src.contains("slices = 2") && src.contains("through"),
        "tests/data/tiny.toml changed"
    );
    let env = Env::new(&src);
    let c = wavedb::app::Common {
        pipeline: env.dir.path().join("p.toml"),
        sets: Vec::new(),
        cache_dir: env.dir.path().join("cache"),
    };
    let s = wavedb::edit::Session::open(&c, None, None, false).unwrap();
    assert_eq!(
        s.fields_held(),
        1,
        "before a frame is asked for, only member 0's fields (which give the frame times) are decoded"
    );
    let frame = s.frames().unwrap().0[0];
    let first = s.mesh(&s.current(), frame).unwrap();
    let used = |e: &wavedb::edit::Edit| -> std::collections::BTreeSet<usize> {
        let sel = e.output.selection().unwrap();
        std::iter::once(0)
            .chain(sel.slices.iter().map(|s| s.member))
            .collect()
    };
    let mut seen = used(&s.current());
    assert_eq!(s.fields_held(), seen.len());
    // Edits that pick other members: the held fields are the members met so far, never past
    // 4 × (2 slices + 1).
    let heights: Vec<f64> = s.state()["members"]
        .as_array()
        .unwrap()
        .iter()
        .map(|m| m["height"].as_f64().unwrap())
        .collect();
    let (low, high) = heights
        .iter()
        .fold((f64::MAX, f64::MIN), |(a, b), &h| (a.min(h), b.max(h)));
    // Flat targets across the reachable band, each nearest to another member.
    for k in 0..7 {
        let peak = low + (high - low) * [0.0, 0.9, 0.2, 0.7, 0.4, 1.0, 0.55][k];
        let body = format!(
            r#"{{"seq": {}, "alpha": 1.0, "target": {{"points": [[0.0, {peak}], [0.3, {peak}]]}}}}"#,
            k + 1
        );
        let (edit, _) = s.apply(body.as_bytes()).unwrap();
        s.mesh(&edit, frame).unwrap();
        seen.extend(used(&edit));
        assert_eq!(s.fields_held(), seen.len().min(12));
    }
    // Tiny's coarse grid gives these 13 members four heights at the section, so the edits
    // meet four members (and member 0): far fewer than the database holds.
    assert!(
        seen.len() >= 4 && seen.len() < 13,
        "{seen:?} of {heights:?}"
    );
    // Every blob removed: the fields are made again from their inputs, and the first edit's
    // frame is the same mesh.
    let blobs = env.dir.path().join("cache/blobs");
    let store = wavedb::cache::Store::open_existing(&env.dir.path().join("cache")).unwrap();
    for e in store.entries().into_iter().filter(|e| e.kind == "sdf") {
        let _ = std::fs::remove_file(blobs.join(&e.digest[..2]).join(&e.digest));
    }
    let again = wavedb::edit::Session::open(&c, None, None, false).unwrap();
    for e in store.entries().into_iter().filter(|e| e.kind == "sdf") {
        let _ = std::fs::remove_file(blobs.join(&e.digest[..2]).join(&e.digest));
    }
    assert_eq!(again.mesh(&again.current(), frame).unwrap(), first);
}
