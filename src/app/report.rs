//! `report.html`, the page a run leaves in its output directory: the run's summary (what
//! changed since the last run, timings, notices), the composite figure and the metrics table,
//! a section per variant, and the database's and members' pictures folded away. One
//! self-contained file with relative links only, so the directory opens from disk anywhere.

use std::collections::{BTreeMap, BTreeSet};
use std::fmt::Write as _;
use std::io::Read as _;
use std::path::Path;
use std::time::Duration;

use super::{RUN_RECORD, RunRecord};
use crate::durable::DirSync;
use crate::engine::Graph;
use crate::engine::exec::{NodeRecord, RunReport, Status};
use crate::pipeline::Role;

/// The report's file name in the output directory.
pub const REPORT: &str = "report.html";

/// Writes `<out>/report.html`. Call it before the run's record replaces the last one: it
/// reads the last run's `run.json` to tell what changed.
pub fn write(
    g: &Graph,
    r: &RunReport,
    record: &RunRecord<'_>,
    out: &Path,
    wall: Duration,
) -> std::io::Result<()> {
    let previous = std::fs::read(out.join(RUN_RECORD))
        .ok()
        .and_then(|b| Previous::parse(&b));
    let html = page(g, r, record, out, wall, previous.as_ref());
    crate::durable::write(&out.join(REPORT), html.as_bytes(), DirSync::Now)
}

/// HTML-escapes text for element content and quoted attribute values.
pub fn esc(s: &str) -> String {
    let mut o = String::with_capacity(s.len());
    for c in s.chars() {
        match c {
            '&' => o.push_str("&amp;"),
            '<' => o.push_str("&lt;"),
            '>' => o.push_str("&gt;"),
            '"' => o.push_str("&quot;"),
            '\'' => o.push_str("&#39;"),
            c => o.push(c),
        }
    }
    o
}

/// A relative path as a URL (percent-encoded, `/` kept), HTML-escaped for an attribute.
pub fn href(path: &str) -> String {
    let mut o = String::new();
    for b in path.bytes() {
        if b.is_ascii_alphanumeric() || b"-._~/=".contains(&b) {
            o.push(b as char);
        } else {
            let _ = write!(o, "%{b:02X}");
        }
    }
    esc(&o)
}

/// Width and height from the start of a PNG file: the signature, then the IHDR chunk whose
/// data begins with both as big-endian `u32`s (bytes 16..24).
pub fn png_size(head: &[u8]) -> Option<(u32, u32)> {
    const SIGNATURE: &[u8] = b"\x89PNG\r\n\x1a\n";
    if head.len() < 24 || &head[..8] != SIGNATURE || &head[12..16] != b"IHDR" {
        return None;
    }
    let be = |b: &[u8]| u32::from_be_bytes([b[0], b[1], b[2], b[3]]);
    let (w, h) = (be(&head[16..20]), be(&head[20..24]));
    (w > 0 && h > 0).then_some((w, h))
}

/// Width and height from the root element of an SVG document wavedb wrote: its `width` and
/// `height` attributes, whole pixels.
pub fn svg_size(head: &str) -> Option<(u32, u32)> {
    let root = head
        .strip_prefix("<svg")
        .filter(|r| r.starts_with(char::is_whitespace))?;
    let root = &root[..root.find('>')?];
    let attr = |name: &str| -> Option<u32> {
        let at = root.find(&format!(" {name}=\""))? + name.len() + 3;
        root[at..].split('"').next()?.parse().ok()
    };
    let (w, h) = (attr("width")?, attr("height")?);
    (w > 0 && h > 0).then_some((w, h))
}

/// True for the files the report shows as pictures.
fn is_picture(path: &str) -> bool {
    path.ends_with(".png") || path.ends_with(".svg")
}

/// A picture file's width and height, from its PNG header or its SVG root.
fn picture_size(path: &Path) -> Option<(u32, u32)> {
    let mut head = Vec::with_capacity(512);
    let f = std::fs::File::open(path).ok()?;
    f.take(512).read_to_end(&mut head).ok()?;
    let head = head.as_slice();
    if path.extension().is_some_and(|e| e == "svg") {
        // The root element is short; a cut inside a character only loses text after it.
        let text = match std::str::from_utf8(head) {
            Ok(t) => t,
            Err(e) => std::str::from_utf8(&head[..e.valid_up_to()]).ok()?,
        };
        svg_size(text)
    } else {
        png_size(head)
    }
}

/// Rows of a CSV text (RFC 4180 quoting: `"a,b"`, `""` inside quotes).
pub fn parse_csv(text: &str) -> Vec<Vec<String>> {
    let mut rows = Vec::new();
    for line in text.lines().filter(|l| !l.trim().is_empty()) {
        let mut row = Vec::new();
        let mut cell = String::new();
        let mut quoted = false;
        let mut chars = line.chars().peekable();
        while let Some(c) = chars.next() {
            match c {
                '"' if quoted && chars.peek() == Some(&'"') => {
                    cell.push('"');
                    chars.next();
                }
                '"' => quoted = !quoted,
                ',' if !quoted => row.push(std::mem::take(&mut cell)),
                c => cell.push(c),
            }
        }
        row.push(cell);
        rows.push(row);
    }
    rows
}

/// A number with four significant digits for reading; other text unchanged.
pub fn readable_number(s: &str) -> String {
    let Ok(v) = s.trim().parse::<f64>() else {
        return s.to_string();
    };
    if !v.is_finite() || !s.contains(['.', 'e', 'E']) {
        return s.to_string();
    }
    if v == 0.0 {
        return "0".into();
    }
    let mag = v.abs().log10().floor() as i32;
    if (-3..5).contains(&mag) {
        let digits = (3 - mag).max(0) as usize;
        let t = format!("{v:.digits$}");
        if t.contains('.') {
            t.trim_end_matches('0').trim_end_matches('.').to_string()
        } else {
            t
        }
    } else {
        format!("{v:.3e}")
    }
}

/// The words for a column of `metrics.csv`, `compare.csv` or `orders.csv`.
pub fn column_words(name: &str) -> String {
    match name {
        "alpha" => "α".into(),
        "align" => "alignment".into(),
        "objective" => "objective (eq. 7)".into(),
        "peak_error" => "shape error at the peak [m]".into(),
        "simultaneous_error" => "simultaneous shape error [m]".into(),
        "seam" => "seam at the section [m]".into(),
        "seam_field" => "seam over the tank [m]".into(),
        other => other.replace('_', " "),
    }
}

/// An HTML table of CSV rows, the first the header: the header in words (the CSV name as a
/// tooltip), numbers rounded for reading (the exact value as a tooltip). `first_cell` may
/// turn a row's first cell into other HTML (a link); it gets the row and returns escaped HTML.
pub fn csv_table(
    rows: &[Vec<String>],
    id: &str,
    first_cell: &dyn Fn(&[String]) -> Option<String>,
) -> String {
    let Some((head, body)) = rows.split_first() else {
        return String::new();
    };
    let mut h = format!(
        "<div class=\"scroll\"><table id=\"{}\"><thead><tr>",
        esc(id)
    );
    for c in head {
        let _ = write!(
            h,
            "<th scope=\"col\" title=\"{}\">{}</th>",
            esc(c),
            esc(&column_words(c))
        );
    }
    h.push_str("</tr></thead><tbody>");
    for row in body {
        h.push_str("<tr>");
        for (k, c) in row.iter().enumerate() {
            let shown = readable_number(c);
            if k == 0 {
                let inner = first_cell(row).unwrap_or_else(|| esc(c));
                let _ = write!(h, "<th scope=\"row\">{inner}</th>");
            } else if shown != *c {
                let _ = write!(
                    h,
                    "<td class=\"num\" title=\"{}\">{}</td>",
                    esc(c),
                    esc(&shown)
                );
            } else if c.parse::<f64>().is_ok() {
                let _ = write!(h, "<td class=\"num\">{}</td>", esc(c));
            } else {
                let _ = write!(h, "<td>{}</td>", esc(c));
            }
        }
        h.push_str("</tr>");
    }
    h.push_str("</tbody></table></div>");
    h
}

/// Sweep coordinates in words: `alpha=0.4` becomes `α = 0.4`, `column_height=0.1`
/// `column height = 0.1`.
pub fn coords_words(coords: &[(String, String)]) -> String {
    coords
        .iter()
        .map(|(l, v)| {
            let l = if l == "alpha" {
                "α".to_string()
            } else {
                l.replace('_', " ")
            };
            format!("{l} = {v}")
        })
        .collect::<Vec<_>>()
        .join(", ")
}

/// Words for the variant and member directories the stages name their files by, from the
/// graph's nodes.
#[derive(Debug, Default, Clone)]
pub struct Names {
    /// Variant directory (`alpha-0.4`) → its coordinates in words (`α = 0.4`), in graph
    /// order; `default` has none.
    pub variants: Vec<(String, String)>,
    /// Member directory (`column_height-0.1`) → words, in graph order.
    pub members: Vec<(String, String)>,
    /// Variant directory → the `variant` text of its row in `metrics.csv` (`alpha=0.4`).
    pub metrics_keys: Vec<(String, String)>,
    /// Directories of `compare` stages.
    pub studies: Vec<String>,
}

impl Names {
    fn from_graph(g: &Graph) -> Names {
        let role = |label: &str| g.axes.iter().find(|a| a.label == label).map(|a| a.role);
        let only = |coords: &[(String, String)], r: Role| -> Vec<(String, String)> {
            coords
                .iter()
                .filter(|(l, _)| role(l) == Some(r))
                .cloned()
                .collect()
        };
        let mut n = Names::default();
        for node in &g.nodes {
            let m = &node.meta;
            let kind = node.kind.name();
            if matches!(kind, "select" | "mesh" | "render")
                && !n.variants.iter().any(|(d, _)| *d == m.variant)
            {
                n.variants.push((
                    m.variant.clone(),
                    coords_words(&only(&m.coords, Role::Variant)),
                ));
            }
            if kind == "render" && !n.metrics_keys.iter().any(|(d, _)| *d == m.variant) {
                // The `report` stage names a row by the render node's coordinates.
                let key: Vec<String> = m.coords.iter().map(|(l, v)| format!("{l}={v}")).collect();
                n.metrics_keys.push((m.variant.clone(), key.join(" ")));
            }
            if !m.member.is_empty() && !n.members.iter().any(|(d, _)| *d == m.member) {
                n.members.push((
                    m.member.clone(),
                    coords_words(&only(&m.coords, Role::Member)),
                ));
            }
            if kind == "compare" {
                n.studies.push(crate::node::sanitize(&m.stage));
            }
        }
        n
    }

    fn variant(&self, dir: &str) -> Option<&str> {
        self.variants
            .iter()
            .find(|(d, _)| d == dir)
            .map(|(_, w)| w.as_str())
    }

    fn member(&self, dir: &str) -> Option<&str> {
        self.members
            .iter()
            .find(|(d, _)| d == dir)
            .map(|(_, w)| w.as_str())
    }
}

/// Where a file of the output directory belongs in the report.
#[derive(Debug, Clone, PartialEq, Eq, PartialOrd, Ord)]
pub enum Place {
    /// `summary/…`: the `report` stage's.
    Summary,
    /// `<variant>/…`, the index into [`Names::variants`].
    Variant(usize),
    /// `<compare stage>/…`.
    Study(String),
    /// `database/…`.
    Database,
    /// `members/<member>/…`, the member's directory.
    Member(String),
    /// Anything else.
    Other,
}

/// The section a file (a path relative to the output directory) belongs to.
pub fn place(path: &str, names: &Names) -> Place {
    let first = path.split('/').next().unwrap_or("");
    if path.split('/').count() < 2 {
        return Place::Other;
    }
    if first == "summary" {
        return Place::Summary;
    }
    if let Some(i) = names.variants.iter().position(|(d, _)| d == first) {
        return Place::Variant(i);
    }
    if names.studies.iter().any(|s| s == first) {
        return Place::Study(first.to_string());
    }
    match first {
        "database" => Place::Database,
        "members" => Place::Member(path.split('/').nth(1).unwrap_or("").to_string()),
        _ => Place::Other,
    }
}

/// The frame number of `frame_0012.png` (`12`).
fn frame_number(file: &str) -> Option<u32> {
    let stem = file.strip_prefix("frame_")?.split('.').next()?;
    stem.parse().ok()
}

/// A caption in words for a file the stages write, from its path (see each kind's
/// `artifacts`); the path itself when it is none of theirs.
pub fn caption(path: &str, names: &Names) -> String {
    let parts: Vec<&str> = path.split('/').collect();
    let file = parts.last().copied().unwrap_or("");
    let for_variant = |dir: &str| match names.variant(dir) {
        Some("") | None => String::new(),
        Some(w) => format!(" for {w}"),
    };
    match place(path, names) {
        Place::Summary => match file {
            "composite.png" => {
                "Every variant (rows) over time (columns): the edited water's mesh previews \
                 (Fig. 7)"
                    .into()
            }
            "metrics.svg" => "Edit quality against α: shape errors and seams".into(),
            "metrics.csv" => "Edit quality of every variant (CSV)".into(),
            _ => path.into(),
        },
        Place::Variant(_) => {
            let v = for_variant(parts[0]);
            match (&parts[1..], frame_number(file)) {
                (["selection.svg"], _) => format!("Selection{v}: target and chosen heights"),
                (["selection.csv"], _) => format!("Selection{v}: the chosen slices (CSV)"),
                (["selection.json"], _) => format!("Selection{v} (JSON)"),
                (["preview", "contact_sheet.png"], _) => {
                    format!("Mesh previews{v}: the shown frames side by side")
                }
                (["preview", _], Some(f)) => format!("Mesh preview{v}, frame {f}"),
                (["meshes", "meshes.pvd"], _) => {
                    format!("Mesh sequence{v} (ParaView collection)")
                }
                (["meshes", "water.usda"], _) => {
                    format!("Mesh sequence{v} as one USD stage (Blender, Houdini)")
                }
                (["meshes", "povray", "scene.pov"], _) => format!("POV-Ray scene{v}"),
                (["meshes", "povray", _], Some(f)) if file.ends_with(".png") => {
                    format!("POV-Ray rendering{v}, frame {f}")
                }
                (["meshes", "povray", _], Some(f)) => format!("POV-Ray mesh{v}, frame {f}"),
                (["meshes", _], Some(f)) => {
                    let ext = file.rsplit('.').next().unwrap_or("").to_uppercase();
                    format!("Mesh{v}, frame {f} ({ext})")
                }
                _ => path.into(),
            }
        }
        Place::Study(stage) => {
            let stem = file.trim_end_matches(".svg");
            match file {
                "compare.csv" => format!("Resolution study {stage}: errors and cost (CSV)"),
                "orders.csv" => format!("Resolution study {stage}: observed orders (CSV)"),
                _ if stem.starts_with("pareto_") && file.ends_with(".svg") => format!(
                    "Error in {} against wall time, with the Pareto front",
                    stem["pareto_".len()..].replace('_', " ")
                ),
                _ if stem.starts_with("convergence_") && file.ends_with(".svg") => format!(
                    "Convergence in {}: errors and observed orders",
                    stem["convergence_".len()..].replace('_', " ")
                ),
                _ => path.into(),
            }
        }
        Place::Database => {
            let v = match parts.get(1) {
                Some(&"default") | None => String::new(),
                Some(d) => format!(" ({})", names.variant(d).unwrap_or(d)),
            };
            match file {
                "max_heights.svg" => {
                    format!("Maximum wave height H of every member (eq. 4){v}")
                }
                "dissimilarity.svg" => {
                    format!("Dissimilarity D between every two members (eq. 5){v}")
                }
                "max_heights.csv" => format!("Maximum wave heights H (CSV){v}"),
                _ => path.into(),
            }
        }
        Place::Member(m) => {
            let who = names.member(&m).unwrap_or(&m).to_string();
            let v = if parts.len() > 3 {
                format!(" ({})", names.variant(parts[2]).unwrap_or(parts[2]))
            } else {
                String::new()
            };
            match file {
                "particles.png" => format!("Member {who}{v}: particles coloured by speed"),
                "density.png" => format!("Member {who}{v}: normalised density (eq. 3)"),
                "sdf.png" => format!("Member {who}{v}: signed distance to the surface"),
                _ => path.into(),
            }
        }
        Place::Other => path.into(),
    }
}

/// What the last run in this directory recorded (its `run.json`).
#[derive(Debug, Clone, Default)]
pub struct Previous {
    wavedb: String,
    pipeline_blake3: String,
    sets: Vec<String>,
    /// Node id → (key, digest).
    nodes: BTreeMap<String, (Option<String>, Option<String>)>,
    order: Vec<String>,
}

impl Previous {
    /// Reads a `run.json`; `None` when it is not one.
    pub fn parse(bytes: &[u8]) -> Option<Previous> {
        let v: serde_json::Value = serde_json::from_slice(bytes).ok()?;
        let text = |v: &serde_json::Value| v.as_str().map(str::to_string);
        let mut p = Previous {
            wavedb: text(&v["wavedb"])?,
            pipeline_blake3: text(&v["pipeline_blake3"]).unwrap_or_default(),
            sets: v["sets"]
                .as_array()
                .map(|a| a.iter().filter_map(text).collect())
                .unwrap_or_default(),
            ..Previous::default()
        };
        for n in v["nodes"].as_array()? {
            let id = text(&n["id"])?;
            p.order.push(id.clone());
            p.nodes.insert(id, (text(&n["key"]), text(&n["digest"])));
        }
        Some(p)
    }
}

/// What changed since the last run, as list items of escaped HTML.
pub fn changes(
    prev: Option<&Previous>,
    record: &RunRecord<'_>,
    nodes: &[NodeRecord],
) -> Vec<String> {
    let mut items = Vec::new();
    let Some(prev) = prev else {
        items.push("No earlier run is recorded in this directory.".into());
        return items;
    };
    if prev.wavedb != record.wavedb {
        items.push(format!(
            "wavedb changed from {} to {}.",
            esc(&prev.wavedb),
            esc(&record.wavedb)
        ));
    }
    if !prev.pipeline_blake3.is_empty() && prev.pipeline_blake3 != record.pipeline_blake3 {
        items.push("The pipeline file changed.".into());
    }
    if prev.sets != record.sets {
        let list = |s: &[String]| {
            if s.is_empty() {
                "none".to_string()
            } else {
                s.iter()
                    .map(|x| format!("<code>{}</code>", esc(x)))
                    .collect::<Vec<_>>()
                    .join(" ")
            }
        };
        items.push(format!(
            "The overrides changed: {} before, {} now.",
            list(&prev.sets),
            list(&record.sets)
        ));
    }
    let mut groups: BTreeMap<u8, (&str, Vec<&str>)> = BTreeMap::new();
    let mut same_output = Vec::new();
    for n in nodes {
        let before = prev.nodes.get(&n.id);
        let group = match (&n.status, before) {
            (Status::Failed, _) => continue,
            (Status::Ran, None) => (0, "Computed, new since the last run"),
            (Status::Ran, Some((k, _))) if *k != n.key => (
                1,
                "Computed, its parameters, inputs or kind version changed",
            ),
            (Status::Ran, Some(_)) => (
                2,
                "Computed again under the last run's key (its cached output was missing or \
                 damaged, or the cache is another)",
            ),
            (Status::Hit, None) => (3, "Read from the cache, new since the last run"),
            (Status::Hit, Some((k, _))) if *k != n.key => (
                4,
                "Read from the cache under another key than last time (an earlier run had \
                 computed it)",
            ),
            (Status::Hit, Some(_)) => continue,
        };
        if n.status == Status::Ran && before.is_some_and(|(_, d)| d.is_some() && *d == n.digest) {
            same_output.push(n.id.as_str());
        }
        groups
            .entry(group.0)
            .or_insert((group.1, vec![]))
            .1
            .push(&n.id);
    }
    let current: BTreeSet<&str> = nodes.iter().map(|n| n.id.as_str()).collect();
    let gone: Vec<&str> = prev
        .order
        .iter()
        .map(String::as_str)
        .filter(|id| !current.contains(id))
        .collect();
    if !gone.is_empty() {
        groups.insert(5, ("In the last run, not in this one", gone));
    }
    if !same_output.is_empty() {
        groups.insert(
            6,
            (
                "Recomputed to the same output as before, so nothing downstream of them changed",
                same_output,
            ),
        );
    }
    if groups.is_empty() && items.is_empty() {
        items.push("Nothing: every node was read from the cache under its last run's key.".into());
    }
    for (what, ids) in groups.into_values() {
        items.push(format!("{what} ({}): {}", ids.len(), id_list(&ids)));
    }
    items
}

/// Node ids as `<code>` items, folded when there are many.
fn id_list(ids: &[&str]) -> String {
    let code = |s: &[&str]| {
        s.iter()
            .map(|id| format!("<code>{}</code>", esc(id)))
            .collect::<Vec<_>>()
            .join(", ")
    };
    if ids.len() <= 12 {
        code(ids)
    } else {
        format!(
            "{}, <details class=\"inline\"><summary>and {} more</summary>{}</details>",
            code(&ids[..8]),
            ids.len() - 8,
            code(&ids[8..])
        )
    }
}

fn seconds(s: f64) -> String {
    if s == 0.0 {
        "0 s".into()
    } else if s < 1.0 {
        if s < 0.0005 {
            "under 1 ms".into()
        } else {
            format!("{:.0} ms", s * 1000.0)
        }
    } else if s < 10.0 {
        format!("{s:.2} s")
    } else if s < 600.0 {
        format!("{s:.1} s")
    } else {
        format!("{:.0} min {:.0} s", (s / 60.0).floor(), s % 60.0)
    }
}

/// A figure: the picture (its size from its PNG header or SVG root) linked to itself, the
/// caption and the path as a link. A file that is not a readable picture becomes a link.
fn figure(out: &Path, path: &str, names: &Names, class: &str) -> String {
    let cap = caption(path, names);
    let Some((w, h)) = picture_size(&out.join(path)) else {
        return link(path, &cap);
    };
    format!(
        "<figure{class}><a href=\"{u}\"><img src=\"{u}\" alt=\"{a}\" width=\"{w}\" \
         height=\"{h}\" loading=\"lazy\"></a><figcaption>{c} <a class=\"path\" href=\"{u}\">{p}</a>\
         </figcaption></figure>",
        class = if class.is_empty() {
            String::new()
        } else {
            format!(" class=\"{class}\"")
        },
        u = href(path),
        a = esc(&cap),
        c = esc(&cap),
        p = esc(path),
    )
}

fn link(path: &str, words: &str) -> String {
    format!(
        "<p class=\"file\">{} <a class=\"path\" href=\"{}\">{}</a></p>",
        esc(words),
        href(path),
        esc(path)
    )
}

const STYLE: &str = "
:root{color-scheme:light;--ink:#1d2430;--muted:#5b6575;--line:#d9dee6;--band:#f4f6f9;--accent:#1f5fa8}
*{box-sizing:border-box}
body{margin:0;font:16px/1.5 system-ui,-apple-system,'Segoe UI',Roboto,'DejaVu Sans',sans-serif;color:var(--ink);background:#fff}
main{max-width:1100px;margin:0 auto;padding:1.5rem 1.25rem 4rem}
header{margin-bottom:1rem}
h1{font-size:1.8rem;margin:0 0 .25rem}
h2{font-size:1.35rem;margin:2.2rem 0 .6rem;padding-top:.4rem;border-top:1px solid var(--line)}
h3{font-size:1.05rem;margin:1.4rem 0 .4rem}
.sub,.muted,figcaption,.file{color:var(--muted)}
nav{font-size:.92rem;margin:.5rem 0 0}
nav a{margin-right:.9rem;white-space:nowrap}
a{color:var(--accent)}
code{font:.88em/1.4 ui-monospace,'DejaVu Sans Mono',monospace;background:var(--band);padding:0 .25em;border-radius:3px;overflow-wrap:anywhere}
dl.facts{display:grid;grid-template-columns:max-content 1fr;gap:.2rem 1rem;margin:.5rem 0}
dl.facts dt{font-weight:600}
dl.facts dd{margin:0}
.status{font-size:1.05rem;padding:.6rem .8rem;background:var(--band);border-left:4px solid var(--accent);border-radius:3px}
.status.failed{border-left-color:#b3261e;background:#fbeceb}
.scroll{overflow-x:auto}
dl.numbers{display:grid;grid-template-columns:repeat(auto-fill,minmax(160px,1fr));gap:.5rem;margin:1rem 0;align-content:start}
dl.numbers>div{background:var(--band);border-radius:4px;padding:.35rem .6rem}
dl.numbers dt{font-size:.8rem;color:var(--muted)}
dl.numbers dd{margin:0;font-size:1.1rem;font-variant-numeric:tabular-nums}
table{border-collapse:collapse;margin:.5rem 0;font-size:.92rem}
th,td{padding:.3rem .6rem;border-bottom:1px solid var(--line);text-align:left;vertical-align:top}
thead th{background:var(--band);font-weight:600}
td.num{text-align:right;font-variant-numeric:tabular-nums}
tbody th{font-weight:600}
figure{margin:1rem 0}
figure img{display:block;max-width:100%;height:auto;border:1px solid var(--line);background:#fff}
figcaption{font-size:.92rem;margin-top:.3rem}
a.path{font:.82rem ui-monospace,'DejaVu Sans Mono',monospace;margin-left:.3rem;overflow-wrap:anywhere}
.grid{display:grid;grid-template-columns:repeat(auto-fill,minmax(320px,1fr));gap:0 1.25rem}
.pair{display:grid;grid-template-columns:minmax(0,1fr) minmax(0,1fr);gap:0 1.25rem;align-items:start}
@media (max-width:800px){.pair{grid-template-columns:1fr}}
details{margin:.8rem 0;border:1px solid var(--line);border-radius:4px;padding:.4rem .8rem}
details>summary{cursor:pointer;font-weight:600}
details.inline{display:inline;border:0;padding:0;margin:0}
details.inline>summary{display:inline;font-weight:400;color:var(--accent)}
ul.files{padding-left:1.2rem}
ul.changes li{margin:.25rem 0}
.notice{background:#fff7e0;border-left:4px solid #c98a00;padding:.4rem .8rem}
";

/// The whole document.
fn page(
    g: &Graph,
    r: &RunReport,
    record: &RunRecord<'_>,
    out: &Path,
    wall: Duration,
    previous: Option<&Previous>,
) -> String {
    let names = Names::from_graph(g);
    let mut files: Vec<String> = r
        .outputs
        .iter()
        .filter_map(|p| p.strip_prefix(out).ok())
        .map(|p| p.to_string_lossy().replace('\\', "/"))
        .collect();
    files.sort();
    files.dedup();
    let mut by_place: BTreeMap<Place, Vec<&str>> = BTreeMap::new();
    for f in &files {
        by_place.entry(place(f, &names)).or_default().push(f);
    }
    let name = &g.pipeline.name;
    let mut body = String::new();
    let mut nav: Vec<(String, String)> = vec![("run".into(), "Run".into())];

    // The run.
    let ran = r.nodes.iter().filter(|n| n.status == Status::Ran).count();
    let hit = r.nodes.iter().filter(|n| n.status == Status::Hit).count();
    let failed: Vec<&NodeRecord> = r
        .nodes
        .iter()
        .filter(|n| n.status == Status::Failed)
        .collect();
    let _ = write!(
        body,
        "<section id=\"run\"><h2>Run</h2><p class=\"status{}\">{} nodes: {ran} computed, {hit} \
         read from the cache, {} failed; {} wall-clock time.</p>",
        if failed.is_empty() { "" } else { " failed" },
        r.nodes.len(),
        failed.len(),
        seconds(wall.as_secs_f64()),
    );
    // Each item as code after `prefix`, joined by `sep`; `none` when there is none.
    let codes = |items: &[String], prefix: &str, sep: &str, none: &str| {
        if items.is_empty() {
            return none.to_string();
        }
        let coded: Vec<String> = items
            .iter()
            .map(|s| format!("<code>{prefix}{}</code>", esc(s)))
            .collect();
        coded.join(sep)
    };
    let sets = codes(&record.sets, "--set ", " ", "none");
    let targets = codes(&record.targets, "", ", ", "every final stage");
    let _ = write!(
        body,
        "<dl class=\"facts\"><dt>Pipeline</dt><dd>{} from <code>{}</code> (blake3 <code>{}</code>)\
         </dd><dt>wavedb</dt><dd>{}</dd><dt>Overrides</dt><dd>{sets}</dd><dt>Targets</dt>\
         <dd>{targets}</dd><dt>Threads</dt><dd>{}</dd><dt>Record</dt><dd><a href=\"{}\">{}</a>: \
         every node's key and output digest</dd></dl>",
        esc(name),
        esc(&record.pipeline),
        esc(&record.pipeline_blake3[..record.pipeline_blake3.len().min(16)]),
        esc(&record.wavedb),
        record.threads,
        href(RUN_RECORD),
        esc(RUN_RECORD),
    );
    if !failed.is_empty() {
        body.push_str("<h3>Failures</h3><ul class=\"changes\">");
        for n in &failed {
            let _ = write!(
                body,
                "<li><code>{}</code>: {}</li>",
                esc(&n.id),
                esc(n.error.as_deref().unwrap_or("an input failed"))
            );
        }
        body.push_str("</ul>");
    }
    body.push_str("<h3>Since the last run</h3><ul class=\"changes\">");
    for item in changes(previous, record, &r.nodes) {
        let _ = write!(body, "<li>{item}</li>");
    }
    body.push_str("</ul>");
    body.push_str(&timings(g, r, wall));
    let notices: Vec<(&str, &str)> = r
        .nodes
        .iter()
        .flat_map(|n| n.notices.iter().map(move |m| (n.id.as_str(), m.as_str())))
        .collect();
    if !notices.is_empty() {
        body.push_str("<h3>Notices</h3><ul class=\"changes\">");
        for (id, m) in notices {
            let _ = write!(
                body,
                "<li class=\"notice\"><code>{}</code>: {}</li>",
                esc(id),
                esc(m)
            );
        }
        body.push_str("</ul>");
    }
    if !record.stale.is_empty() {
        let _ = write!(
            body,
            "<h3>Stale files</h3><p>This directory also holds the files of {} nodes this \
             pipeline does not have (from earlier runs); <code>wavedb clean</code> with this \
             run's pipeline and overrides removes them.</p><ul class=\"files\">",
            record.stale.len(),
        );
        for id in record.stale {
            let _ = write!(body, "<li><code>{}</code></li>", esc(id));
        }
        body.push_str("</ul>");
    }
    body.push_str("</section>");

    // The results over every variant.
    let metrics = std::fs::read_to_string(out.join("summary/metrics.csv"))
        .ok()
        .filter(|_| files.iter().any(|f| f == "summary/metrics.csv"))
        .map(|t| parse_csv(&t))
        .unwrap_or_default();
    if let Some(summary) = by_place.get(&Place::Summary) {
        nav.push(("results".into(), "Results".into()));
        body.push_str("<section id=\"results\"><h2>Results</h2>");
        for f in summary.iter().filter(|f| f.ends_with("composite.png")) {
            body.push_str(&figure(out, f, &names, "wide"));
        }
        if metrics.len() > 1 {
            // The table is read back from the file the report stage wrote: the page then
            // shows exactly the numbers a reader downloads, without decoding an output.
            let variant_link = |row: &[String]| {
                let dir = names
                    .metrics_keys
                    .iter()
                    .find(|(_, k)| Some(k) == row.first())?
                    .0
                    .as_str();
                let words = names.variant(dir).filter(|w| !w.is_empty()).unwrap_or(dir);
                Some(format!(
                    "<a href=\"#{}\">{}</a>",
                    esc(&anchor(dir)),
                    esc(words)
                ))
            };
            let _ = write!(
                body,
                "<h3>Edit quality of every variant</h3>{}<p class=\"file\">Exact values in \
                 <a class=\"path\" href=\"{}\">summary/metrics.csv</a>; hover a number to see \
                 it.</p>",
                csv_table(&metrics, "metrics", &variant_link),
                href("summary/metrics.csv")
            );
        }
        for f in summary.iter().filter(|f| {
            !(f.ends_with("composite.png") || (f.ends_with("metrics.csv") && metrics.len() > 1))
        }) {
            body.push_str(&if is_picture(f) {
                figure(out, f, &names, "")
            } else {
                link(f, &caption(f, &names))
            });
        }
        body.push_str("</section>");
    }

    // One section per variant.
    for (i, (dir, words)) in names.variants.iter().enumerate() {
        let Some(vf) = by_place.get(&Place::Variant(i)) else {
            continue;
        };
        let title = if words.is_empty() {
            "The edit".to_string()
        } else {
            words.clone()
        };
        nav.push((anchor(dir), title.clone()));
        let _ = write!(
            body,
            "<section class=\"variant\" id=\"{}\"><h2>{}</h2>",
            esc(&anchor(dir)),
            esc(&title)
        );
        let pick = |pred: &dyn Fn(&str) -> bool| -> Vec<&str> {
            vf.iter().copied().filter(|f| pred(f)).collect()
        };
        let sheet = pick(&|f| f.ends_with("/preview/contact_sheet.png"));
        let selection = pick(&|f| f.ends_with("/selection.svg"));
        // The selection plot beside the variant's numbers, the contact sheet (wide, one
        // picture per frame) below them.
        body.push_str("<div class=\"pair\">");
        for f in &selection {
            body.push_str(&figure(out, f, &names, ""));
        }
        let key = names.metrics_keys.iter().find(|(d, _)| d == dir);
        if let (Some((_, key)), Some((head, rows))) = (key, metrics.split_first())
            && let Some(row) = rows.iter().find(|r| r.first() == Some(key))
        {
            body.push_str("<dl class=\"numbers\">");
            for (h, v) in head.iter().zip(row).skip(1) {
                let _ = write!(
                    body,
                    "<div><dt title=\"{}\">{}</dt><dd title=\"{}\">{}</dd></div>",
                    esc(h),
                    esc(&column_words(h)),
                    esc(v),
                    esc(&readable_number(v))
                );
            }
            body.push_str("</dl>");
        }
        body.push_str("</div>");
        for f in &sheet {
            body.push_str(&figure(out, f, &names, "wide"));
        }
        let frames = pick(&|f| f.contains("/preview/frame_") && f.ends_with(".png"));
        if !frames.is_empty() {
            let _ = write!(
                body,
                "<details><summary>Single preview frames ({})</summary><div class=\"grid\">",
                frames.len()
            );
            for f in &frames {
                body.push_str(&figure(out, f, &names, ""));
            }
            body.push_str("</div></details>");
        }
        let pov = pick(&|f| f.contains("/meshes/povray/") && f.ends_with(".png"));
        if !pov.is_empty() {
            body.push_str("<h3>POV-Ray renderings</h3><div class=\"grid\">");
            for f in &pov {
                body.push_str(&figure(out, f, &names, ""));
            }
            body.push_str("</div>");
        }
        body.push_str("<h3>Files</h3><ul class=\"files\">");
        let meshes = pick(&|f| {
            let rest = &f[dir.len() + 1..];
            rest.starts_with("meshes/")
                && rest.matches('/').count() == 1
                && !rest.ends_with(".vtp")
                && frame_number(rest.rsplit('/').next().unwrap_or("")).is_some()
        });
        for f in pick(&|f| f.ends_with("/meshes/meshes.pvd") || f.ends_with("/meshes/water.usda")) {
            let _ = write!(
                body,
                "<li>{} <a class=\"path\" href=\"{}\">{}</a></li>",
                esc(&caption(f, &names)),
                href(f),
                esc(f)
            );
        }
        if let Some(first) = meshes.first() {
            let ext = first.rsplit('.').next().unwrap_or("").to_uppercase();
            let folder = format!("{dir}/meshes/");
            let _ = write!(
                body,
                "<li>The mesh of every frame: {} {} files in <a class=\"path\" href=\"{}\">{}</a>\
                 </li>",
                meshes.len(),
                esc(&ext),
                href(&folder),
                esc(&folder)
            );
        }
        let shown: BTreeSet<&str> = selection
            .iter()
            .chain(&sheet)
            .chain(&frames)
            .chain(&pov)
            .chain(&meshes)
            .copied()
            .filter(|f| !f.ends_with(".pvd"))
            .collect();
        // The collection's `.vtp` frames and the stage's layers open through those two files.
        for f in vf.iter().filter(|f| {
            !shown.contains(**f)
                && !f.ends_with("/meshes/meshes.pvd")
                && !f.ends_with("/meshes/water.usda")
                && !f.contains("/meshes/usd/")
                && !f.ends_with(".vtp")
        }) {
            if f.contains("/meshes/povray/") && !f.ends_with("scene.pov") {
                continue;
            }
            let _ = write!(
                body,
                "<li>{} <a class=\"path\" href=\"{}\">{}</a></li>",
                esc(&caption(f, &names)),
                href(f),
                esc(f)
            );
        }
        body.push_str("</ul></section>");
    }

    // Resolution studies.
    for study in &names.studies {
        let Some(sf) = by_place.get(&Place::Study(study.clone())) else {
            continue;
        };
        let id = format!("study-{}", anchor(study));
        nav.push((id.clone(), format!("Study {study}")));
        let _ = write!(
            body,
            "<section id=\"{}\"><h2>Resolution study {}</h2>",
            esc(&id),
            esc(study)
        );
        for f in sf.iter().filter(|f| f.ends_with(".csv")) {
            let rows = std::fs::read_to_string(out.join(f))
                .map(|t| parse_csv(&t))
                .unwrap_or_default();
            let _ = write!(
                body,
                "<h3>{}</h3>{}<p class=\"file\"><a class=\"path\" href=\"{}\">{}</a></p>",
                esc(caption(f, &names).trim_end_matches(" (CSV)")),
                csv_table(&rows, &anchor(f), &|_| None),
                href(f),
                esc(f)
            );
        }
        body.push_str("<div class=\"grid\">");
        for f in sf.iter().filter(|f| is_picture(f)) {
            body.push_str(&figure(out, f, &names, ""));
        }
        body.push_str("</div></section>");
    }

    // The database and its members, folded.
    if let Some(db) = by_place.get(&Place::Database) {
        nav.push(("database".into(), "Database".into()));
        let pictures = db.iter().filter(|f| is_picture(f)).count();
        let _ = write!(
            body,
            "<section id=\"database\"><h2>Database</h2><details><summary>Maximum heights H and \
             dissimilarity D ({pictures} pictures)</summary><div class=\"pair\">"
        );
        let mut plots: Vec<&str> = db.iter().copied().filter(|f| is_picture(f)).collect();
        // H (eq. 4) before D (eq. 5), as the method defines them.
        plots.sort_by_key(|f| (!f.ends_with("max_heights.svg"), f.to_string()));
        for f in plots {
            body.push_str(&figure(out, f, &names, ""));
        }
        body.push_str("</div><ul class=\"files\">");
        for f in db.iter().filter(|f| !is_picture(f)) {
            let _ = write!(
                body,
                "<li>{} <a class=\"path\" href=\"{}\">{}</a></li>",
                esc(&caption(f, &names)),
                href(f),
                esc(f)
            );
        }
        body.push_str("</ul></details></section>");
    }
    let members: Vec<(&str, &Vec<&str>)> = names
        .members
        .iter()
        .filter_map(|(m, _)| Some((m.as_str(), by_place.get(&Place::Member(m.clone()))?)))
        .collect();
    if !members.is_empty() {
        nav.push(("members".into(), "Members".into()));
        let _ = write!(
            body,
            "<section id=\"members\"><h2>Members</h2><details><summary>The {} simulations: \
             particles, density and distance fields</summary>",
            members.len()
        );
        let rank = |f: &str| {
            ["particles.png", "density.png", "sdf.png"]
                .iter()
                .position(|n| f.ends_with(n))
                .unwrap_or(3)
        };
        for (m, mf) in members {
            let mut mf = mf.clone();
            mf.sort_by_key(|f| (rank(f), f.to_string()));
            let _ = write!(
                body,
                "<h3>{}</h3><div class=\"grid\">",
                esc(names.member(m).filter(|w| !w.is_empty()).unwrap_or(m))
            );
            for f in mf {
                body.push_str(&figure(out, f, &names, ""));
            }
            body.push_str("</div>");
        }
        body.push_str("</details></section>");
    }

    // Everything else, and every node.
    nav.push(("nodes".into(), "Nodes".into()));
    body.push_str("<section id=\"nodes\"><h2>Nodes and other files</h2>");
    if let Some(other) = by_place.get(&Place::Other) {
        let _ = write!(
            body,
            "<details><summary>Other files ({})</summary><ul class=\"files\">",
            other.len()
        );
        for f in other {
            let _ = write!(
                body,
                "<li><a class=\"path\" href=\"{}\">{}</a></li>",
                href(f),
                esc(f)
            );
        }
        body.push_str("</ul></details>");
    }
    let _ = write!(
        body,
        "<details><summary>Every node of the run ({})</summary><div class=\"scroll\"><table \
         id=\"node-table\"><thead><tr><th>node</th><th>kind</th><th>status</th><th>seconds</th>\
         <th>bytes</th><th>digest</th></tr></thead><tbody>",
        r.nodes.len()
    );
    for n in &r.nodes {
        let digest = n.digest.as_deref().map_or("", |d| &d[..d.len().min(16)]);
        let status = match n.status {
            Status::Hit => "cache",
            Status::Ran => "computed",
            Status::Failed => "failed",
        };
        let _ = write!(
            body,
            "<tr><td><code>{}</code></td><td>{} v{}</td><td>{status}</td><td class=\"num\">{:.3}\
             </td><td class=\"num\">{}</td><td><code>{}</code></td></tr>",
            esc(&n.id),
            esc(&n.kind),
            n.version,
            n.seconds,
            n.bytes,
            esc(digest)
        );
    }
    body.push_str("</tbody></table></div></details></section>");

    let nav_html: Vec<String> = nav
        .iter()
        .map(|(id, w)| format!("<a href=\"#{}\">{}</a>", esc(id), esc(w)))
        .collect();
    format!(
        "<!doctype html>\n<html lang=\"en\"><head><meta charset=\"utf-8\"><meta name=\"viewport\" \
         content=\"width=device-width, initial-scale=1\"><title>{t} — wavedb report</title>\
         <style>{STYLE}</style></head><body><main><header><h1>{t}</h1><p class=\"sub\">wavedb \
         run report of <code>{p}</code></p><nav>{nav}</nav></header>{body}</main></body></html>\n",
        t = esc(name),
        p = esc(&record.pipeline),
        nav = nav_html.join(""),
    )
}

/// An id for an element from a directory or file name (letters, digits, `-`, `_`, `.`).
fn anchor(dir: &str) -> String {
    let s: String = dir
        .chars()
        .map(|c| {
            if c.is_ascii_alphanumeric() || "-_.".contains(c) {
                c
            } else {
                '-'
            }
        })
        .collect();
    format!("v-{s}")
}

/// Compute time per stage, in pipeline order, with what ran and what the cache gave.
fn timings(g: &Graph, r: &RunReport, wall: Duration) -> String {
    let mut stages: Vec<(&str, &str, [usize; 3], f64)> = Vec::new();
    for n in &r.nodes {
        let i = match stages.iter().position(|s| s.0 == n.stage) {
            Some(i) => i,
            None => {
                stages.push((&n.stage, &n.kind, [0; 3], 0.0));
                stages.len() - 1
            }
        };
        let k = match n.status {
            Status::Ran => 0,
            Status::Hit => 1,
            Status::Failed => 2,
        };
        stages[i].2[k] += 1;
        stages[i].3 += n.seconds;
    }
    let order = |s: &str| g.pipeline.stages.iter().position(|x| x.name == s);
    stages.sort_by_key(|s| order(s.0));
    let total: f64 = stages.iter().map(|s| s.3).sum();
    let mut h = format!(
        "<h3>Timings</h3><p class=\"muted\">{} wall-clock; {} of compute summed over the nodes \
         computed (they run in parallel, so the sum may exceed the wall-clock time; a node \
         read from the cache costs none).</p><div class=\"scroll\"><table id=\"timings\"><thead>\
         <tr><th>stage</th><th>kind</th><th>nodes</th><th>computed</th><th>from the cache</th>\
         <th>failed</th><th>compute</th><th>share</th></tr></thead><tbody>",
        seconds(wall.as_secs_f64()),
        seconds(total)
    );
    for (stage, kind, [ran, hit, failed], s) in &stages {
        let share = if total > 0.0 { 100.0 * s / total } else { 0.0 };
        let _ = write!(
            h,
            "<tr><th scope=\"row\">{}</th><td>{}</td><td class=\"num\">{}</td><td class=\"num\">\
             {ran}</td><td class=\"num\">{hit}</td><td class=\"num\">{failed}</td><td \
             class=\"num\">{}</td><td class=\"num\">{share:.0} %</td></tr>",
            esc(stage),
            esc(kind),
            ran + hit + failed,
            seconds(*s)
        );
    }
    h.push_str("</tbody></table></div>");
    h
}

#[cfg(test)]
mod tests {
    use super::*;

    fn names() -> Names {
        Names {
            variants: vec![
                ("alpha-1".into(), "α = 1".into()),
                ("alpha-0.4".into(), "α = 0.4".into()),
            ],
            members: vec![("column_height-0.1".into(), "column height = 0.1".into())],
            metrics_keys: vec![("alpha-0.4".into(), "alpha=0.4".into())],
            studies: vec!["compare".into()],
        }
    }

    #[test]
    fn escaping_covers_markup_and_both_quotes() {
        assert_eq!(
            esc(r#"<a href="x">'&'</a>"#),
            "&lt;a href=&quot;x&quot;&gt;&#39;&amp;&#39;&lt;/a&gt;"
        );
        assert_eq!(esc("α = 0.4"), "α = 0.4");
        assert_eq!(href("alpha-0.4/meshes/"), "alpha-0.4/meshes/");
        assert_eq!(href("a b/\"x\"&#.png"), "a%20b/%22x%22%26%23.png");
    }

    #[test]
    fn png_size_reads_the_ihdr_and_refuses_anything_else() {
        let png = crate::render::Image::new(7, 5, [255, 255, 255]).to_png();
        assert_eq!(png_size(&png), Some((7, 5)));
        assert_eq!(png_size(&png[..23]), None, "too short");
        let mut not_png = png.clone();
        not_png[1] = b'J';
        assert_eq!(png_size(&not_png), None, "another signature");
        let mut other_chunk = png.clone();
        other_chunk[12..16].copy_from_slice(b"tEXt");
        assert_eq!(png_size(&other_chunk), None, "IHDR must come first");
        let dir = tempfile::tempdir().unwrap();
        let wide = crate::render::Image::new(1300, 2, [0, 0, 0]).to_png();
        std::fs::write(dir.path().join("w.png"), wide).unwrap();
        assert_eq!(picture_size(&dir.path().join("w.png")), Some((1300, 2)));
        assert_eq!(picture_size(&dir.path().join("missing.png")), None);
    }

    #[test]
    fn svg_size_reads_the_root_element_and_refuses_anything_else() {
        let chart = crate::render::line_chart_svg(&crate::render::Chart {
            width: 640,
            height: 400,
            ..Default::default()
        })
        .finish();
        assert_eq!(svg_size(&chart), Some((640, 400)));
        assert_eq!(svg_size("<svg width=\"3\">"), None, "no height");
        assert_eq!(svg_size("<svg width=\"0\" height=\"4\">"), None, "empty");
        assert_eq!(
            svg_size("<html width=\"3\" height=\"4\">"),
            None,
            "not an svg"
        );
        assert_eq!(svg_size("<svg width=\"3\" height=\"4\""), None, "cut short");
        let dir = tempfile::tempdir().unwrap();
        // The head read is 512 bytes; a character cut at its end does not hide the root.
        std::fs::write(dir.path().join("c.svg"), &chart).unwrap();
        assert_eq!(picture_size(&dir.path().join("c.svg")), Some((640, 400)));
        let mut odd = String::from("<svg width=\"5\" height=\"6\">");
        odd.push_str(&"α".repeat(400));
        std::fs::write(dir.path().join("o.svg"), &odd).unwrap();
        assert_eq!(picture_size(&dir.path().join("o.svg")), Some((5, 6)));
    }

    #[test]
    fn captions_are_words_from_the_stages_paths() {
        let n = names();
        let cases = [
            (
                "alpha-0.4/selection.svg",
                "Selection for α = 0.4: target and chosen heights",
            ),
            (
                "alpha-1/preview/contact_sheet.png",
                "Mesh previews for α = 1: the shown frames side by side",
            ),
            (
                "alpha-1/preview/frame_0012.png",
                "Mesh preview for α = 1, frame 12",
            ),
            (
                "alpha-1/meshes/meshes.pvd",
                "Mesh sequence for α = 1 (ParaView collection)",
            ),
            (
                "alpha-1/meshes/frame_0003.ply",
                "Mesh for α = 1, frame 3 (PLY)",
            ),
            (
                "alpha-1/meshes/povray/frame_0003.png",
                "POV-Ray rendering for α = 1, frame 3",
            ),
            (
                "database/default/max_heights.svg",
                "Maximum wave height H of every member (eq. 4)",
            ),
            (
                "database/default/dissimilarity.svg",
                "Dissimilarity D between every two members (eq. 5)",
            ),
            (
                "members/column_height-0.1/particles.png",
                "Member column height = 0.1: particles coloured by speed",
            ),
            (
                "members/column_height-0.1/alpha-1/sdf.png",
                "Member column height = 0.1 (α = 1): signed distance to the surface",
            ),
            (
                "summary/composite.png",
                "Every variant (rows) over time (columns): the edited water's mesh previews \
                 (Fig. 7)",
            ),
            (
                "compare/pareto_front_error.svg",
                "Error in front error against wall time, with the Pareto front",
            ),
            ("elsewhere/thing.png", "elsewhere/thing.png"),
            ("alpha-1/unknown.bin", "alpha-1/unknown.bin"),
        ];
        for (path, want) in cases {
            assert_eq!(caption(path, &n), want, "{path}");
        }
        let mut default = Names::default();
        default.variants.push(("default".into(), String::new()));
        assert_eq!(
            caption("default/selection.svg", &default),
            "Selection: target and chosen heights"
        );
    }

    #[test]
    fn files_are_placed_by_their_first_directory() {
        let n = names();
        assert_eq!(place("summary/metrics.csv", &n), Place::Summary);
        assert_eq!(place("alpha-0.4/selection.png", &n), Place::Variant(1));
        assert_eq!(
            place("compare/orders.csv", &n),
            Place::Study("compare".into())
        );
        assert_eq!(place("database/default/x.png", &n), Place::Database);
        assert_eq!(
            place("members/column_height-0.1/density.png", &n),
            Place::Member("column_height-0.1".into())
        );
        assert_eq!(place("alpha-0.7/selection.png", &n), Place::Other);
        assert_eq!(place("loose.png", &n), Place::Other);
    }

    #[test]
    fn csv_becomes_a_table_in_words_with_exact_values_as_tooltips() {
        let rows = parse_csv(
            "variant,alpha,peak_error,method\nalpha=0.4,0.4,0.015009120383895546,greedy\n\
             \"a,\"\"b\"\"\",1,0,<x>\n",
        );
        assert_eq!(rows.len(), 3);
        assert_eq!(rows[2], ["a,\"b\"", "1", "0", "<x>"]);
        let link = |r: &[String]| (r[0] == "alpha=0.4").then(|| "<a href=\"#v\">α</a>".into());
        let t = csv_table(&rows, "metrics", &link);
        assert!(t.contains("<table id=\"metrics\">"), "{t}");
        assert!(
            t.contains("<th scope=\"col\" title=\"peak_error\">shape error at the peak [m]</th>")
        );
        assert!(
            t.contains("<th scope=\"row\"><a href=\"#v\">α</a></th>"),
            "{t}"
        );
        assert!(t.contains("<td class=\"num\" title=\"0.015009120383895546\">0.01501</td>"));
        assert!(t.contains("<th scope=\"row\">a,&quot;b&quot;</th>"), "{t}");
        assert!(t.contains("<td>&lt;x&gt;</td>"), "{t}");
        assert_eq!(t.matches("<tr>").count(), 3);
        assert_eq!(csv_table(&[], "x", &|_| None), "");
    }

    #[test]
    fn numbers_read_with_four_significant_digits() {
        assert_eq!(readable_number("3.0458983375393993"), "3.046");
        assert_eq!(readable_number("0.0025743210599535986"), "0.002574");
        assert_eq!(readable_number("1.5e-7"), "1.500e-7");
        assert_eq!(readable_number("12345.678"), "12346");
        assert_eq!(readable_number("123456.7"), "1.235e5");
        assert_eq!(readable_number("0.0"), "0");
        assert_eq!(readable_number("1.0"), "1");
        assert_eq!(readable_number("8"), "8");
        assert_eq!(readable_number("greedy"), "greedy");
    }

    #[test]
    fn changes_tell_what_ran_and_why_against_the_last_record() {
        let node = |id: &str, status: Status, key: &str, digest: &str| NodeRecord {
            id: id.into(),
            stage: "s".into(),
            kind: "k".into(),
            version: 1,
            key: Some(key.into()),
            digest: Some(digest.into()),
            status,
            seconds: 0.0,
            bytes: 0,
            error: None,
            notices: vec![],
        };
        let nodes = vec![
            node("same", Status::Hit, "k1", "d1"),
            node("changed", Status::Ran, "k2new", "d2"),
            node("cutoff", Status::Ran, "k3new", "d3"),
            node("new", Status::Ran, "k4", "d4"),
        ];
        let record = RunRecord {
            wavedb: "1".into(),
            pipeline: "p.toml".into(),
            pipeline_blake3: "b".into(),
            sets: vec!["stages.select.alpha=0.4".into()],
            targets: vec![],
            threads: 1,
            nodes: &nodes,
            stale: &[],
        };
        let prev = br#"{"wavedb":"1","pipeline_blake3":"b","sets":[],"nodes":[
            {"id":"same","key":"k1","digest":"d1"},
            {"id":"changed","key":"k2","digest":"d2old"},
            {"id":"cutoff","key":"k3","digest":"d3"},
            {"id":"gone","key":"k5","digest":"d5"}]}"#;
        let prev = Previous::parse(prev).unwrap();
        let items = changes(Some(&prev), &record, &nodes).join("\n");
        assert!(
            items.contains("none before, <code>stages.select.alpha=0.4</code> now"),
            "{items}"
        );
        assert!(items.contains("Computed, new since the last run (1): <code>new</code>"));
        assert!(items.contains(
            "Computed, its parameters, inputs or kind version changed (2): <code>changed</code>, \
             <code>cutoff</code>"
        ));
        assert!(items.contains("In the last run, not in this one (1): <code>gone</code>"));
        assert!(items.contains("nothing downstream of them changed (1): <code>cutoff</code>"));
        assert!(!items.contains("<code>same</code>"), "{items}");
        assert!(!items.contains("pipeline file changed"));
        let first = changes(None, &record, &nodes);
        assert_eq!(first, ["No earlier run is recorded in this directory."]);
        let all_hits = vec![node("same", Status::Hit, "k1", "d1")];
        let record = RunRecord {
            sets: vec![],
            nodes: &all_hits,
            ..record
        };
        let prev = Previous::parse(br#"{"wavedb":"1","pipeline_blake3":"b","nodes":[{"id":"same","key":"k1","digest":"d1"}]}"#).unwrap();
        assert_eq!(
            changes(Some(&prev), &record, &all_hits),
            ["Nothing: every node was read from the cache under its last run's key."]
        );
        assert!(Previous::parse(b"not json").is_none());
    }
}
