//! Architecture invariants that the compiler does not check, read off the source text
//! (ARCHITECTURE.md states them).

use std::path::{Path, PathBuf};

fn rust_files(dir: &Path) -> Vec<PathBuf> {
    let mut out = Vec::new();
    let mut stack = vec![dir.to_path_buf()];
    while let Some(d) = stack.pop() {
        for e in std::fs::read_dir(&d).unwrap() {
            let p = e.unwrap().path();
            if p.is_dir() {
                stack.push(p);
            } else if p.extension().is_some_and(|x| x == "rs") {
                out.push(p);
            }
        }
    }
    out.sort();
    out
}

/// The lines of `text` outside the body of `fn name` (an exception the invariant states).
fn outside_fn<'t>(text: &'t str, name: &str) -> Vec<(usize, &'t str)> {
    let mut inside = false;
    let mut out = Vec::new();
    for (n, line) in text.lines().enumerate() {
        if line.starts_with(&format!("pub fn {name}(")) || line.starts_with(&format!("fn {name}("))
        {
            inside = true;
        }
        if !inside {
            out.push((n + 1, line));
        }
        if inside && line == "}" {
            inside = false;
        }
    }
    out
}

/// Stage kinds never touch the file system: the engine stores and writes what they return, and
/// the command layer reads the machine's facts (its memory) and hands them down. The one
/// exception is the POV-Ray call of the `mesh` adapter, whose scene must be a file.
#[test]
fn stages_never_touch_the_file_system() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("src");
    let mut files = rust_files(&root.join("stages"));
    files.push(root.join("stages.rs"));
    let forbidden = [
        "std::fs",
        "fs::",
        "File::",
        "/proc/",
        "/sys/",
        "OpenOptions",
    ];
    let mut found = Vec::new();
    for f in &files {
        let text = std::fs::read_to_string(f).unwrap();
        for (n, line) in outside_fn(&text, "povray_png") {
            let code = line.split("//").next().unwrap_or("");
            if let Some(p) = forbidden.iter().find(|p| code.contains(*p)) {
                found.push(format!("{}:{n}: {p} in `{}`", f.display(), line.trim()));
            }
        }
    }
    assert!(found.is_empty(), "{}", found.join("\n"));
}

/// Each module's layer, from the bottom (`testing` is the unit tests' helpers, in `lib.rs`): a module imports only modules of lower layers, so the
/// layers read bottom-up with no arrow climbing (ARCHITECTURE.md, and `lib.rs`'s list).
const LAYERS: &[(&str, u32)] = &[
    ("testing", 0),
    ("codec", 0),
    ("params", 0),
    ("node", 0),
    ("durable", 0),
    ("vtk", 0),
    ("mps", 1),
    ("field", 1),
    ("selection", 1),
    ("features", 2),
    ("mesh", 2),
    ("render", 3),
    ("study", 4),
    ("stages", 5),
    ("pipeline", 6),
    ("cache", 6),
    ("engine", 7),
    ("app", 8),
    ("edit", 9),
    ("submit", 9),
];

#[test]
fn no_module_imports_one_above_it() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("src");
    let layer = |m: &str| LAYERS.iter().find(|(n, _)| *n == m).map(|(_, l)| *l);
    let mut found = Vec::new();
    for e in std::fs::read_dir(&root).unwrap() {
        let p = e.unwrap().path();
        let Some(m) = p.file_stem().and_then(|s| s.to_str()) else {
            continue;
        };
        if p.is_dir() || matches!(m, "lib" | "main") {
            continue;
        }
        let own = layer(m).unwrap_or_else(|| panic!("module {m} has no layer in LAYERS"));
        let mut files = vec![p.clone()];
        if root.join(m).is_dir() {
            files.extend(rust_files(&root.join(m)));
        }
        for f in files {
            let text = std::fs::read_to_string(&f).unwrap();
            for (n, line) in text.lines().enumerate() {
                let code = line.split("//").next().unwrap_or("");
                for part in code.split("crate::").skip(1) {
                    let used: String = part
                        .chars()
                        .take_while(|c| c.is_ascii_alphanumeric() || *c == '_')
                        .collect();
                    if used == m {
                        continue;
                    }
                    match layer(&used) {
                        Some(l) if l < own => {}
                        _ => found.push(format!(
                            "{}:{}: {m} (layer {own}) uses crate::{used}",
                            f.display(),
                            n + 1
                        )),
                    }
                }
            }
        }
    }
    assert!(found.is_empty(), "{}", found.join("\n"));
}
