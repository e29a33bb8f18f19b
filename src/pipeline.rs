//! Pipeline files: parsing, `--set` overrides, sweeps, and located diagnostics.
//!
//! A pipeline is a TOML file with a `[pipeline]` header and one `[stages.<name>]` table per
//! stage (see README, "Pipeline files"). This module turns the text into a [`Pipeline`]: stage
//! definitions in dependency order, each with its parameter table and the sweep [`Axis`]es found
//! in it. It knows nothing of stage kinds beyond their names; parameter checking against a kind's
//! schema happens in [`crate::engine`], which reports through [`ConfigError`] with the spans kept
//! here. A stage table's keys `kind`, `inputs` and `ephemeral` belong to the engine, and its
//! `resources` table to schedulers (`wavedb submit`); all others are the kind's parameters.

use std::collections::{BTreeMap, BTreeSet};
use std::path::{Component, Path, PathBuf};

use toml::Value;

/// A bad-input diagnostic: where (file, line, column or `--set` argument), which key, and what
/// would be valid. The CLI prints it and exits with code 2.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("{location}: {}{message}", if self.key.is_empty() || self.location.ends_with(self.key.as_str()) { String::new() } else { format!("{}: ", self.key) })]
pub struct ConfigError {
    /// `file:line:column`, `file`, or `--set ARG`.
    pub location: String,
    /// Dotted key path, e.g. `stages.select.alpha`; empty when the error concerns the whole file.
    pub key: String,
    /// Lower-case message that says what would be valid.
    pub message: String,
}

/// One swept parameter: the values a stage's parameter takes across its variants.
#[derive(Debug, Clone, PartialEq)]
pub struct Axis {
    /// Readable label used in node ids, e.g. `column_height` or `alpha`.
    pub label: String,
    /// The stage that sweeps it.
    pub stage: String,
    /// Key paths inside the stage's parameter table: one, or several for sweeps zipped
    /// together with the same `zip = "label"`.
    pub paths: Vec<Vec<PathSeg>>,
    /// The values, in sweep order: one per path.
    pub values: Vec<Vec<Value>>,
    /// Members form a database (gathered); variants stay apart.
    pub role: Role,
    /// Set for a database-size sweep (`count = { sweep = [..] }` in a member range): the
    /// axis sets no parameter, and picks its members where they are gathered.
    pub thins: Option<Thinning>,
}

/// The members each value of a database-size sweep keeps. One member axis holds every point
/// of every count, so a point that several counts share is one member, simulated once.
#[derive(Debug, Clone, PartialEq)]
pub struct Thinning {
    /// Label of the member axis it thins.
    pub members: String,
    /// Per value of the sweep, the indices of the member axis's values it keeps, ascending.
    pub keep: Vec<Vec<usize>>,
}

/// Whether a gathering stage collapses an axis (members) or keeps it (variants).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Role {
    /// Values are members of one database: gathering stages collect them.
    Member,
    /// Values are alternative variants: every downstream stage keeps them apart.
    Variant,
}

/// One segment of a key path.
#[derive(Debug, Clone, PartialEq, Eq, PartialOrd, Ord)]
pub enum PathSeg {
    /// A table key.
    Key(String),
    /// An array index.
    Index(usize),
}

/// Formats a key path the way diagnostics print it: `a.b[0].c`.
pub fn path_string(path: &[PathSeg]) -> String {
    let mut s = String::new();
    for seg in path {
        match seg {
            PathSeg::Key(k) => {
                if !s.is_empty() {
                    s.push('.');
                }
                s.push_str(k);
            }
            PathSeg::Index(i) => s.push_str(&format!("[{i}]")),
        }
    }
    s
}

/// One `[stages.<name>]` table.
#[derive(Debug, Clone, PartialEq)]
pub struct StageDef {
    /// The stage's name (the table key).
    pub name: String,
    /// Its kind, e.g. `simulate`.
    pub kind: String,
    /// Upstream stage names, in port order.
    pub inputs: Vec<String>,
    /// The kind's parameters, sweeps still in place.
    pub params: toml::Table,
    /// The sweeps found in `params`, in key-path order.
    pub axes: Vec<Axis>,
    /// `ephemeral = true`: record the digest, do not store the output.
    pub ephemeral: bool,
    /// The `[stages.<name>.resources]` table (cpus, memory, time for a cluster scheduler),
    /// unchecked here and empty when absent. Not a parameter: it never enters a node key.
    pub resources: toml::Table,
}

/// A parsed pipeline: stages in dependency order (inputs before the stages that use them).
#[derive(Debug, Clone)]
pub struct Pipeline {
    /// The file it was read from.
    pub file: PathBuf,
    /// `[pipeline] name`.
    pub name: String,
    /// Output directory, relative to the working directory (never absolute, never `..`).
    pub output: PathBuf,
    /// Stages in dependency order.
    pub stages: Vec<StageDef>,
    spans: Spans,
    overridden: BTreeSet<String>,
}

/// Byte spans of every key in the file, by dotted path, and the text to turn them into lines.
#[derive(Debug, Clone, Default)]
struct Spans {
    source: String,
    keys: BTreeMap<String, std::ops::Range<usize>>,
}

impl Pipeline {
    /// Reads and parses `file`, applying `overrides` (`stages.select.alpha=0.4`, TOML value
    /// syntax; a bare word is taken as a string).
    pub fn load(file: &Path, overrides: &[String]) -> Result<Pipeline, ConfigError> {
        let source = std::fs::read_to_string(file).map_err(|e| ConfigError {
            location: file.display().to_string(),
            key: String::new(),
            message: format!("cannot read the pipeline file: {e}"),
        })?;
        Self::parse(file, &source, overrides)
    }

    /// The text the pipeline was parsed from (before overrides).
    pub fn source(&self) -> &str {
        &self.spans.source
    }

    /// Parses pipeline text as if read from `file`.
    pub fn parse(file: &Path, source: &str, overrides: &[String]) -> Result<Pipeline, ConfigError> {
        let fname = file.display().to_string();
        let mut doc: toml::Table = toml::from_str(source).map_err(|e| {
            let why = e.message().trim();
            let Some(span) = e.span() else {
                return ConfigError {
                    location: fname.clone(),
                    key: String::new(),
                    message: format!("not valid TOML: {why}"),
                };
            };
            let at = line_col(source, span.start);
            // The parser notices an unclosed bracket only where the next key or table begins.
            let (location, message) = match unclosed_before(source, span.start) {
                Some((open, offset)) => (
                    format!("{fname}:{}", line_col(source, offset)),
                    format!(
                        "not valid TOML: this `{open}` is not closed (at {at}: {why}); add \
                         the `{}` that closes it",
                        if open == '{' { '}' } else { ']' }
                    ),
                ),
                None => (format!("{fname}:{at}"), format!("not valid TOML: {why}")),
            };
            ConfigError {
                location,
                key: String::new(),
                message,
            }
        })?;
        let mut spans = Spans {
            source: source.to_string(),
            keys: BTreeMap::new(),
        };
        if let Ok(table) = toml::de::DeTable::parse(source) {
            collect_spans(table.get_ref(), "", &mut spans.keys);
        }
        let mut overridden = BTreeSet::new();
        for arg in overrides {
            let key = apply_override(&mut doc, arg)?;
            overridden.insert(key);
        }
        let mut p = Pipeline {
            file: file.to_path_buf(),
            name: String::new(),
            output: PathBuf::new(),
            stages: Vec::new(),
            spans,
            overridden,
        };
        p.read_doc(doc)?;
        Ok(p)
    }

    /// A diagnostic for `key` (full dotted path such as `stages.select.alpha`), located at the
    /// key's line and column when it comes from the file, or at the `--set` that gave it.
    pub fn error(&self, key: &str, message: impl Into<String>) -> ConfigError {
        ConfigError {
            location: self.locate(key).0,
            key: key.to_string(),
            message: message.into(),
        }
    }

    /// Where `key` (full dotted path) is set: the `--set` argument that gave it, or its
    /// `file:line:column`; and whether that is the key itself (`false`: the nearest enclosing
    /// key in the file, e.g. the stage's table for a parameter left at its default).
    pub fn locate(&self, key: &str) -> (String, bool) {
        let fname = self.file.display().to_string();
        if let Some(o) = self.overridden.iter().find(|o| key.starts_with(o.as_str())) {
            return (format!("--set {o}"), true);
        }
        // Walk up the path until a key with a known span is found.
        let mut k = key.to_string();
        loop {
            if let Some(span) = self.spans.keys.get(&k) {
                let at = format!("{fname}:{}", line_col(&self.spans.source, span.start));
                return (at, k == key);
            }
            match k.rfind(['.', '[']) {
                Some(pos) => k.truncate(pos),
                None => return (fname, false),
            }
        }
    }

    /// The stage named `name`.
    pub fn stage(&self, name: &str) -> Option<&StageDef> {
        self.stages.iter().find(|s| s.name == name)
    }

    fn read_doc(&mut self, mut doc: toml::Table) -> Result<(), ConfigError> {
        for key in doc.keys() {
            if key != "pipeline" && key != "stages" {
                return Err(self.error(
                    key,
                    "unknown top-level table: expected `pipeline` or `stages`",
                ));
            }
        }
        let header = match doc.remove("pipeline") {
            Some(Value::Table(t)) => t,
            Some(_) => return Err(self.error("pipeline", "must be a table")),
            None => {
                return Err(self.error(
                    "",
                    "missing the `[pipeline]` table with `name` and `output`",
                ));
            }
        };
        for (k, v) in &header {
            match (k.as_str(), v) {
                ("name", Value::String(s)) => self.name = s.clone(),
                ("output", Value::String(s)) => {
                    self.output =
                        safe_relative_path(s).map_err(|m| self.error("pipeline.output", m))?
                }
                ("name" | "output", _) => {
                    return Err(self.error(&format!("pipeline.{k}"), "must be a string"));
                }
                _ => {
                    return Err(self.error(
                        &format!("pipeline.{k}"),
                        "unknown key: `[pipeline]` takes `name` and `output`",
                    ));
                }
            }
        }
        if self.name.is_empty()
            || !self
                .name
                .chars()
                .all(|c| c.is_ascii_alphanumeric() || "-_.".contains(c))
        {
            return Err(self.error(
                "pipeline.name",
                "must be a non-empty name of letters, digits, `-`, `_` or `.`",
            ));
        }
        if self.output.as_os_str().is_empty() {
            self.output = PathBuf::from("out").join(&self.name);
        }
        let stages = match doc.remove("stages") {
            Some(Value::Table(t)) => t,
            Some(_) => {
                return Err(self.error("stages", "must be a table of `[stages.<name>]` tables"));
            }
            None => return Err(self.error("", "no stages: add `[stages.<name>]` tables")),
        };
        if stages.is_empty() {
            return Err(self.error("stages", "no stages: add `[stages.<name>]` tables"));
        }
        let mut defs = Vec::new();
        for (name, v) in stages {
            let key = format!("stages.{name}");
            if !valid_name(&name) {
                return Err(self.error(&key, "stage names use letters, digits, `-` and `_` only"));
            }
            let Value::Table(mut t) = v else {
                return Err(self.error(&key, "must be a table"));
            };
            let kind = match t.remove("kind") {
                Some(Value::String(s)) => s,
                Some(_) => return Err(self.error(&format!("{key}.kind"), "must be a string")),
                None => return Err(self.error(&key, "missing `kind`")),
            };
            let inputs = match t.remove("inputs") {
                None => Vec::new(),
                Some(Value::Array(a)) => {
                    let mut v = Vec::new();
                    for (i, x) in a.into_iter().enumerate() {
                        match x {
                            Value::String(s) => v.push(s),
                            _ => {
                                return Err(self.error(
                                    &format!("{key}.inputs[{i}]"),
                                    "must be a stage name (a string)",
                                ));
                            }
                        }
                    }
                    v
                }
                Some(_) => {
                    return Err(
                        self.error(&format!("{key}.inputs"), "must be a list of stage names")
                    );
                }
            };
            let ephemeral = match t.remove("ephemeral") {
                None => false,
                Some(Value::Boolean(b)) => b,
                Some(_) => {
                    return Err(self.error(&format!("{key}.ephemeral"), "must be true or false"));
                }
            };
            let resources = match t.remove("resources") {
                None => toml::Table::new(),
                Some(Value::Table(r)) => r,
                Some(_) => {
                    return Err(self.error(
                        &format!("{key}.resources"),
                        "must be a table: `resources = { cpus = 2, memory = \"4G\", time = \"1:00:00\" }`",
                    ));
                }
            };
            let mut axes = Vec::new();
            let default_role = if kind == "simulate" {
                Role::Member
            } else {
                Role::Variant
            };
            let mut params = Value::Table(t);
            find_sweeps(
                self,
                &name,
                &mut params,
                &mut Vec::new(),
                default_role,
                &mut axes,
            )?;
            let Value::Table(mut params) = params else {
                unreachable!("stage params stay a table")
            };
            if kind == "dissimilarity" {
                axes.push(self.tile_axis(&name, &params, &axes)?);
                // The sweep's place, which each node's tile fills.
                params.insert("tile".into(), Value::Integer(0));
            }
            defs.push(StageDef {
                name,
                kind,
                inputs,
                params,
                axes,
                ephemeral,
                resources,
            });
        }
        self.stages = self.order_stages(defs)?;
        // Label -> (stage, the sweep's key, whether it is a `dissimilarity` stage's tiles).
        let mut labels: BTreeMap<String, (String, String, bool)> = BTreeMap::new();
        for s in &self.stages {
            for a in &s.axes {
                let here = (
                    s.name.clone(),
                    format!("stages.{}.{}", s.name, path_string(&a.paths[0])),
                    s.kind == "dissimilarity" && a.label == "tile",
                );
                let Some(other) = labels.insert(a.label.clone(), here.clone()) else {
                    continue;
                };
                // The tiles' label is wavedb's, so the user's sweep is the one to rename.
                let (user, tiles) = if here.2 {
                    (&other, &here)
                } else {
                    (&here, &other)
                };
                let why = if here.2 || other.2 {
                    format!(
                        "the sweep label `tile` names the tiles of stage `{}`: give this sweep \
                         another `name = \"...\"`",
                        tiles.0
                    )
                } else {
                    format!(
                        "the sweep label `{}` is used by stage `{}` too: give one of them \
                         `name = \"...\"`",
                        a.label, other.0
                    )
                };
                return Err(self.error(&user.1, why));
            }
        }
        Ok(())
    }

    /// The member axis `tile` of a `dissimilarity` stage: one node per tile of its `blocks`
    /// (`features::tiles`), which `features` gathers like members. `blocks` fixes the number of
    /// nodes, so it cannot be swept, and `tile` is not the user's to set.
    fn tile_axis(
        &self,
        stage: &str,
        params: &toml::Table,
        axes: &[Axis],
    ) -> Result<Axis, ConfigError> {
        let key = |k: &str| format!("stages.{stage}.{k}");
        if params.contains_key("tile") {
            return Err(self.error(
                &key("tile"),
                "`tile` is set by wavedb, one node per tile of `blocks`: remove it",
            ));
        }
        if let Some(a) = axes.iter().find(|a| {
            a.paths
                .iter()
                .any(|p| p.first() == Some(&PathSeg::Key("blocks".into())))
        }) {
            return Err(self.error(
                &format!("stages.{stage}.{}", path_string(&a.paths[0])),
                "`blocks` cannot be swept: each value cuts the members into another number of \
                 tiles, so run the pipeline once per value (`--set`)",
            ));
        }
        let max = crate::features::tiles::MAX_BLOCKS;
        let blocks = match params.get("blocks") {
            Some(Value::Integer(b)) if (1..=max as i64).contains(b) => *b as usize,
            Some(_) => {
                return Err(self.error(
                    &key("blocks"),
                    format!(
                        "must be an integer from 1 to {max}: the blocks the members are cut into, \
                         one node per pair of blocks"
                    ),
                ));
            }
            None => {
                return Err(self.error(
                    &key("blocks"),
                    "missing: give `blocks = B`, the blocks the members are cut into (B (B + 1) / 2 \
                     tiles, one node each)",
                ));
            }
        };
        Ok(Axis {
            label: "tile".into(),
            stage: stage.to_string(),
            paths: vec![vec![PathSeg::Key("tile".into())]],
            values: (0..crate::features::tiles::tile_count(blocks))
                .map(|t| vec![Value::Integer(t as i64)])
                .collect(),
            role: Role::Member,
            thins: None,
        })
    }

    /// Topological order (Kahn's algorithm, ties by name so the order is reproducible).
    fn order_stages(&self, defs: Vec<StageDef>) -> Result<Vec<StageDef>, ConfigError> {
        let names: BTreeSet<&str> = defs.iter().map(|d| d.name.as_str()).collect();
        for d in &defs {
            for (i, inp) in d.inputs.iter().enumerate() {
                if !names.contains(inp.as_str()) {
                    let valid: Vec<&str> = names.iter().copied().filter(|n| *n != d.name).collect();
                    return Err(self.error(
                        &format!("stages.{}.inputs[{i}]", d.name),
                        format!("no stage named `{inp}`; stages are: {}", valid.join(", ")),
                    ));
                }
            }
        }
        let mut done: BTreeSet<String> = BTreeSet::new();
        let mut order = Vec::new();
        let mut rest = defs;
        while !rest.is_empty() {
            let pos = rest
                .iter()
                .position(|d| d.inputs.iter().all(|i| done.contains(i)));
            match pos {
                Some(p) => {
                    let d = rest.remove(p);
                    done.insert(d.name.clone());
                    order.push(d);
                }
                None => {
                    let cyc: Vec<&str> = rest.iter().map(|d| d.name.as_str()).collect();
                    // Blame a `--set` that changed a stage's inputs, if one did.
                    let key = |n: &str| format!("stages.{n}.inputs");
                    let at = cyc
                        .iter()
                        .find(|n| self.locate(&key(n)).0.starts_with("--set "))
                        .unwrap_or(&cyc[0]);
                    return Err(self.error(
                        &key(at),
                        format!("the inputs form a cycle among stages {}: a stage cannot depend on itself", cyc.join(", ")),
                    ));
                }
            }
        }
        Ok(order)
    }
}

fn valid_name(s: &str) -> bool {
    !s.is_empty()
        && s.chars()
            .all(|c| c.is_ascii_alphanumeric() || c == '-' || c == '_')
}

/// A relative path without `..`, root or prefix components.
pub fn safe_relative_path(s: &str) -> Result<PathBuf, String> {
    let p = PathBuf::from(s);
    if s.is_empty() {
        return Err("must not be empty".into());
    }
    for c in p.components() {
        match c {
            Component::Normal(_) | Component::CurDir => {}
            _ => {
                return Err(format!(
                    "`{s}` must be a relative path without `..` (it is resolved against the working directory; use --out for another place)"
                ));
            }
        }
    }
    Ok(p)
}

/// The innermost `{` or `[` of `source` never closed (outside strings and comments), with
/// its offset, when it lies on a line before that of `offset` and that line begins a new
/// key or table. That is how an unclosed inline table or array shows: the
/// parser reports the next line, where it expected a comma.
fn unclosed_before(source: &str, offset: usize) -> Option<(char, usize)> {
    let offset = offset.min(source.len());
    let line_start = source[..offset].rfind('\n').map_or(0, |i| i + 1);
    let rest = source[line_start..].lines().next().unwrap_or("");
    if !begins_key_or_table(rest.trim_start()) {
        return None;
    }
    let bytes = source.as_bytes();
    let mut open: Vec<(char, usize)> = Vec::new();
    let mut i = 0;
    while i < bytes.len() {
        match bytes[i] {
            b'#' => {
                while i < bytes.len() && bytes[i] != b'\n' {
                    i += 1;
                }
            }
            q @ (b'"' | b'\'') => {
                let start = i;
                let triple = bytes[i..].starts_with(&[q; 3]);
                let delim = &bytes[i..i + if triple { 3 } else { 1 }];
                i += delim.len();
                while i < bytes.len() && !bytes[i..].starts_with(delim) {
                    if !triple && bytes[i] == b'\n' {
                        break;
                    }
                    if q == b'"' && bytes[i] == b'\\' {
                        i += 1;
                    }
                    i += 1;
                }
                // The line reported lies inside a string: nothing to say about brackets.
                if start < line_start && line_start <= i {
                    return None;
                }
                i += delim.len() - 1;
            }
            b'{' | b'[' => open.push((bytes[i] as char, i)),
            b'}' | b']' => {
                open.pop();
            }
            _ => {}
        }
        i += 1;
    }
    // Brackets still open at the end of the file are the unclosed ones.
    open.into_iter().rev().find(|&(_, at)| at < line_start)
}

/// True when a line (its leading blanks gone) begins `key =` or a `[table]` header.
fn begins_key_or_table(line: &str) -> bool {
    // A dotted key of bare or quoted parts, loosely.
    let is_key = |k: &str| {
        !k.is_empty()
            && k.chars()
                .all(|c| c.is_alphanumeric() || "_-.\"' ".contains(c))
    };
    let line = line.split('#').next().unwrap_or("").trim_end();
    if let Some(inner) = line.strip_prefix('[') {
        let inner = inner.trim_start_matches('[');
        return inner.ends_with(']') && is_key(inner.trim_end_matches(']'));
    }
    line.split_once('=')
        .is_some_and(|(key, _)| is_key(key.trim()))
}

/// 1-based `line:column` of a byte offset.
fn line_col(source: &str, offset: usize) -> String {
    let before = &source[..offset.min(source.len())];
    let line = before.matches('\n').count() + 1;
    let col = before.rsplit('\n').next().map_or(0, |l| l.chars().count()) + 1;
    format!("{line}:{col}")
}

fn collect_spans(
    table: &toml::de::DeTable<'_>,
    prefix: &str,
    out: &mut BTreeMap<String, std::ops::Range<usize>>,
) {
    for (k, v) in table.iter() {
        let key = if prefix.is_empty() {
            k.get_ref().to_string()
        } else {
            format!("{prefix}.{}", k.get_ref())
        };
        out.insert(key.clone(), k.span());
        collect_value_spans(v.get_ref(), &key, out);
    }
}

fn collect_value_spans(
    v: &toml::de::DeValue<'_>,
    key: &str,
    out: &mut BTreeMap<String, std::ops::Range<usize>>,
) {
    match v {
        toml::de::DeValue::Table(t) => collect_spans(t, key, out),
        toml::de::DeValue::Array(a) => {
            for (i, x) in a.iter().enumerate() {
                let k = format!("{key}[{i}]");
                out.insert(k.clone(), x.span());
                collect_value_spans(x.get_ref(), &k, out);
            }
        }
        _ => {}
    }
}

/// Applies one `--set path=value`; returns the dotted path it set.
fn apply_override(doc: &mut toml::Table, arg: &str) -> Result<String, ConfigError> {
    let err = |m: String| ConfigError {
        location: format!("--set {arg}"),
        key: String::new(),
        message: m,
    };
    let Some((path, raw)) = arg.split_once('=') else {
        return Err(err(
            "expected `stages.<stage>.<key>=<value>`, e.g. `stages.select.alpha=0.4`".into(),
        ));
    };
    let path = path.trim();
    let segs: Vec<&str> = path.split('.').collect();
    if segs.len() < 2
        || segs.iter().any(|s| s.is_empty())
        || !(segs[0] == "stages" || segs[0] == "pipeline")
    {
        return Err(err(format!(
            "`{path}` must start with `stages.<stage>.` or `pipeline.`"
        )));
    }
    if segs[0] == "stages" && segs.len() < 3 {
        return Err(err(format!(
            "`{path}` names a stage, not a key: use `stages.<stage>.<key>=<value>`"
        )));
    }
    // A bare word is a string; a value that opens TOML syntax (a table, an array, a quoted
    // string) must parse as TOML, or the mistake would pass on as a string.
    let value = match toml::from_str::<toml::Table>(&format!("v = {raw}")) {
        Ok(mut t) => t.remove("v").expect("parsed key v"),
        Err(e) if raw.trim_start().starts_with(['{', '[', '"', '\'']) => {
            let why = e.message().trim_end_matches('\n').to_string();
            return Err(ConfigError {
                key: path.to_string(),
                ..err(format!(
                    "the value is not valid TOML: {why}; e.g. `{path}={{ sweep = [0.2, 0.4] }}`, \
                     `[1, 2]` or `\"text\"` (quote the whole argument in the shell)"
                ))
            });
        }
        Err(_) => Value::String(raw.to_string()),
    };
    if segs[0] == "stages" {
        let stage_exists = doc.get("stages").and_then(|s| s.get(segs[1])).is_some();
        if !stage_exists {
            let names: Vec<String> = doc
                .get("stages")
                .and_then(|s| s.as_table())
                .map(|t| t.keys().cloned().collect())
                .unwrap_or_default();
            return Err(err(format!(
                "no stage named `{}`; stages are: {}",
                segs[1],
                names.join(", ")
            )));
        }
    }
    let mut cur = doc;
    for (i, seg) in segs.iter().enumerate() {
        if i + 1 == segs.len() {
            cur.insert(seg.to_string(), value);
            break;
        }
        let next = cur
            .entry(seg.to_string())
            .or_insert_with(|| Value::Table(toml::Table::new()));
        match next {
            Value::Table(t) => cur = t,
            _ => return Err(err(format!("`{}` is not a table", segs[..=i].join(".")))),
        }
    }
    Ok(path.to_string())
}

/// Finds sweep tables (`{ sweep = [...] }` or `{ from, to, count }`) anywhere in a stage's
/// parameters, records them as axes and leaves the first value in their place. A table with
/// a `preset` is a target (`{ preset = "ramp", from, to }`), never a sweep itself, though
/// its values may be.
fn find_sweeps(
    p: &Pipeline,
    stage: &str,
    v: &mut Value,
    path: &mut Vec<PathSeg>,
    default_role: Role,
    axes: &mut Vec<Axis>,
) -> Result<(), ConfigError> {
    let key = |path: &[PathSeg]| format!("stages.{stage}.{}", path_string(path));
    match v {
        Value::Table(t)
            if !t.contains_key("preset")
                && (t.contains_key("sweep")
                    || t.contains_key("from")
                    || t.contains_key("count")) =>
        {
            let k = key(path);
            let mut role = default_role;
            let mut zip = None;
            let mut label = path
                .iter()
                .filter_map(|s| match s {
                    PathSeg::Key(k) => Some(k.as_str()),
                    PathSeg::Index(_) => None,
                })
                .collect::<Vec<_>>()
                .join("_");
            for (name, x) in t.iter() {
                match (name.as_str(), x) {
                    ("sweep" | "from" | "to" | "count", _) => {}
                    ("role", Value::String(r)) if r == "member" => role = Role::Member,
                    ("role", Value::String(r)) if r == "variant" => role = Role::Variant,
                    ("role", _) => {
                        return Err(
                            p.error(&format!("{k}.role"), "must be \"member\" or \"variant\"")
                        );
                    }
                    ("name", Value::String(n)) if valid_name(n) => label = n.clone(),
                    ("zip", Value::String(n)) if valid_name(n) => zip = Some(n.clone()),
                    ("zip", _) => {
                        return Err(p.error(
                            &format!("{k}.zip"),
                            "must be a label of letters, digits, `-` and `_`",
                        ));
                    }
                    ("name", _) => {
                        return Err(p.error(
                            &format!("{k}.name"),
                            "must be a label of letters, digits, `-` and `_`",
                        ));
                    }
                    _ => {
                        return Err(p.error(
                            &format!("{k}.{name}"),
                            "unknown key in a sweep: a sweep is `{ sweep = [..] }` or `{ from = .., to = .., count = .. }`, optionally with `name`, `role` and `zip`",
                        ));
                    }
                }
            }
            let mut thinning = None;
            let values = if let Some(s) = t.get("sweep") {
                if t.contains_key("from") || t.contains_key("to") || t.contains_key("count") {
                    return Err(p.error(
                        &k,
                        "a sweep has either `sweep = [..]` or `from`/`to`/`count`, not both",
                    ));
                }
                match s {
                    Value::Array(a) if !a.is_empty() => a.clone(),
                    Value::Array(_) => {
                        return Err(p.error(
                            &format!("{k}.sweep"),
                            "an empty sweep: give at least one value",
                        ));
                    }
                    _ => return Err(p.error(&format!("{k}.sweep"), "must be a list of values")),
                }
            } else if let Some(Value::Table(c)) = t.get("count") {
                if role != Role::Member {
                    return Err(p.error(
                        &format!("{k}.count"),
                        "a swept count sizes a database, so it needs a member sweep: one in a \
                         `simulate` stage, or one with `role = \"member\"`",
                    ));
                }
                if zip.is_some() {
                    return Err(p.error(
                        &format!("{k}.zip"),
                        "a range whose count is swept cannot be zipped: give it its own sweep",
                    ));
                }
                let (counts, name) = count_sweep(p, &k, c)?;
                let (values, keep) = nested_range_values(p, &k, t, &counts)?;
                thinning = Some((name, counts, keep));
                values
            } else {
                range_values(p, &k, t)?
            };
            for (i, x) in values.iter().enumerate() {
                if matches!(x, Value::Table(_)) && x.get("sweep").is_some() {
                    return Err(p.error(&format!("{k}.sweep[{i}]"), "sweeps do not nest"));
                }
            }
            // Values are compared by `==` among those that print alike (a hash of TOML values
            // is not defined), so a sweep of a million values is checked in linear time.
            let mut seen: std::collections::HashMap<String, Vec<usize>> = Default::default();
            for (i, x) in values.iter().enumerate() {
                let alike = seen.entry(x.to_string()).or_default();
                if alike.iter().any(|&j| values[j] == *x) {
                    return Err(if thinning.is_some() {
                        p.error(
                            &format!("{k}.count"),
                            format!(
                                "two points of the counts round to the same value {x} (12 \
                                 significant digits): sweep fewer members over this range"
                            ),
                        )
                    } else {
                        p.error(
                            &format!("{k}.sweep[{i}]"),
                            format!("the value {x} appears twice in the sweep"),
                        )
                    });
                }
                alike.push(i);
            }
            *v = values[0].clone();
            let values: Vec<Vec<Value>> = values.into_iter().map(|x| vec![x]).collect();
            if let Some(z) = zip {
                if let Some(a) = axes.iter_mut().find(|a| a.label == z) {
                    if a.thins.is_some() {
                        // A database size makes no nodes of its own, so a value zipped to it
                        // would reach no simulation.
                        return Err(p.error(
                            &format!("{k}.zip"),
                            format!(
                                "`{z}` is a database size (a swept `count`), which nothing can be \
                                 zipped to: sweep this value on its own, or zip it with another sweep"
                            ),
                        ));
                    }
                    if a.values.len() != values.len() {
                        return Err(p.error(
                            &k,
                            format!(
                                "sweeps zipped as `{z}` must have the same length ({} and {})",
                                a.values.len(),
                                values.len()
                            ),
                        ));
                    }
                    a.paths.push(path.clone());
                    for (row, x) in a.values.iter_mut().zip(values) {
                        row.extend(x);
                    }
                    return Ok(());
                }
                label = z;
            }
            axes.push(Axis {
                label: label.clone(),
                stage: stage.to_string(),
                paths: vec![path.clone()],
                values,
                role,
                thins: None,
            });
            if let Some((name, counts, keep)) = thinning {
                let mut at = path.clone();
                at.push(PathSeg::Key("count".into()));
                axes.push(Axis {
                    label: name,
                    stage: stage.to_string(),
                    paths: vec![at],
                    values: counts
                        .iter()
                        .map(|&c| vec![Value::Integer(c as i64)])
                        .collect(),
                    role: Role::Variant,
                    thins: Some(Thinning {
                        members: label,
                        keep,
                    }),
                });
            }
        }
        Value::Table(t) => {
            for (name, x) in t.iter_mut() {
                path.push(PathSeg::Key(name.clone()));
                find_sweeps(p, stage, x, path, default_role, axes)?;
                path.pop();
            }
        }
        Value::Array(a) => {
            for (i, x) in a.iter_mut().enumerate() {
                path.push(PathSeg::Index(i));
                find_sweeps(p, stage, x, path, default_role, axes)?;
                path.pop();
            }
        }
        _ => {}
    }
    Ok(())
}

/// The ends of a range sweep, and whether both are integers (its values are then integers
/// where they fall on one).
fn range_ends(p: &Pipeline, k: &str, t: &toml::Table) -> Result<(f64, f64, bool), ConfigError> {
    let num = |name: &str| -> Result<f64, ConfigError> {
        match t.get(name) {
            Some(Value::Float(f)) if f.is_finite() => Ok(*f),
            Some(Value::Integer(i)) => Ok(*i as f64),
            Some(_) => Err(p.error(&format!("{k}.{name}"), "must be a finite number")),
            None => Err(p.error(
                k,
                format!("a range sweep needs `from`, `to` and `count`; `{name}` is missing"),
            )),
        }
    };
    let ints = matches!(t.get("from"), Some(Value::Integer(_)))
        && matches!(t.get("to"), Some(Value::Integer(_)));
    Ok((num("from")?, num("to")?, ints))
}

/// Greatest common divisor (Euclid).
fn gcd(mut a: u64, mut b: u64) -> u64 {
    while b != 0 {
        (a, b) = (b, a % b);
    }
    a
}

/// The point `i / n` of the way from `from` to `to` (`n` ≥ 1).
fn range_point(from: f64, to: f64, ints: bool, i: u64, n: u64) -> Value {
    // The fraction in lowest terms, `p / q`: the same for the same point of any count (the
    // 3rd of 5 is the 5th of 9), so the members of nested counts are bit-identical and share
    // their keys. Computed as `(to - from) · p / q`, the order the plain formula always had,
    // so a point whose fraction is already in lowest terms keeps its value (a range through
    // 0 still has an exact 0). Rounded to 12 significant digits, so that 0.2 + 0.325 reads
    // 0.525 in node ids and keys rather than 0.5250000000000001.
    // The first point is `from` as written, as a plain `count = 1` has it, so a database
    // size of 1 is the same member however it is asked for.
    if i == 0 {
        return if ints && from.fract() == 0.0 {
            Value::Integer(from as i64)
        } else {
            Value::Float(from)
        };
    }
    let g = gcd(i, n).max(1);
    let (p, q) = (i / g, n / g);
    let x = from + (to - from) * p as f64 / q as f64;
    let x = format!("{x:.11e}").parse::<f64>().unwrap_or(x);
    if ints && x.fract() == 0.0 {
        Value::Integer(x as i64)
    } else {
        Value::Float(x)
    }
}

fn range_values(p: &Pipeline, k: &str, t: &toml::Table) -> Result<Vec<Value>, ConfigError> {
    let (from, to, ints) = range_ends(p, k, t)?;
    let count = match t.get("count") {
        Some(Value::Integer(c)) if *c >= 1 && *c <= 100_000 => *c as usize,
        Some(Value::Integer(_)) => {
            return Err(p.error(&format!("{k}.count"), "must be between 1 and 100000"));
        }
        Some(_) => {
            return Err(p.error(
                &format!("{k}.count"),
                "must be a whole number, or a sweep of them (`{ sweep = [5, 9, 17] }`)",
            ));
        }
        None => {
            return Err(p.error(
                k,
                "a range sweep needs `from`, `to` and `count`; `count` is missing",
            ));
        }
    };
    let n = (count as u64 - 1).max(1);
    if count == 1 {
        return Ok(vec![range_point(from, to, ints, 0, n)]);
    }
    Ok((0..=n).map(|i| range_point(from, to, ints, i, n)).collect())
}

/// The most members a database-size sweep may make: as many as one range may hold.
const MAX_MEMBERS: usize = 100_000;

/// The counts of a database-size sweep, `count = { sweep = [5, 9, 17] }`, and its label
/// (`members`, or the sweep's `name`).
fn count_sweep(
    p: &Pipeline,
    k: &str,
    c: &toml::Table,
) -> Result<(Vec<usize>, String), ConfigError> {
    let ck = format!("{k}.count");
    let mut name = "members".to_string();
    for (key, x) in c {
        match (key.as_str(), x) {
            ("sweep", _) => {}
            ("name", Value::String(n)) if valid_name(n) => name = n.clone(),
            ("name", _) => {
                return Err(p.error(
                    &format!("{ck}.name"),
                    "must be a label of letters, digits, `-` and `_`",
                ));
            }
            _ => {
                return Err(p.error(
                    &format!("{ck}.{key}"),
                    "unknown key in a swept count: it is `{ sweep = [5, 9, 17] }`, optionally \
                     with `name` (the label in node ids, `members` by default)",
                ));
            }
        }
    }
    let list = match c.get("sweep") {
        Some(Value::Array(a)) if !a.is_empty() => a,
        Some(Value::Array(_)) => {
            return Err(p.error(
                &format!("{ck}.sweep"),
                "an empty sweep: give at least one member count",
            ));
        }
        Some(_) => {
            return Err(p.error(
                &format!("{ck}.sweep"),
                "must be a list of member counts, e.g. `[5, 9, 17]`",
            ));
        }
        None => {
            return Err(p.error(
                &ck,
                "must be a whole number, or a sweep of them (`{ sweep = [5, 9, 17] }`)",
            ));
        }
    };
    let mut counts = Vec::with_capacity(list.len());
    let mut seen = BTreeSet::new();
    for (i, x) in list.iter().enumerate() {
        let at = format!("{ck}.sweep[{i}]");
        let n = match x {
            Value::Integer(n) if (1..=MAX_MEMBERS as i64).contains(n) => *n as usize,
            _ => {
                return Err(p.error(
                    &at,
                    format!(
                        "{x} is not a member count: give a whole number from 1 to {MAX_MEMBERS}"
                    ),
                ));
            }
        };
        if !seen.insert(n) {
            return Err(p.error(&at, format!("the count {n} appears twice in the sweep")));
        }
        counts.push(n);
    }
    Ok((counts, name))
}

/// The members of a range swept at several `counts`: every count's points once, in order
/// along the range, and per count the indices of its points among them.
fn nested_range_values(
    p: &Pipeline,
    k: &str,
    t: &toml::Table,
    counts: &[usize],
) -> Result<(Vec<Value>, Vec<Vec<usize>>), ConfigError> {
    let (from, to, ints) = range_ends(p, k, t)?;
    // A point is the fraction i/(count - 1) in lowest terms, so the points two counts share
    // are found exactly. A count of 1 has the one point 0/1, `from` as written, as every
    // other count starts.
    let mut points: std::collections::HashMap<(u64, u64), usize> = Default::default();
    let mut per_count: Vec<Vec<(u64, u64)>> = Vec::with_capacity(counts.len());
    for &c in counts {
        let n = (c as u64 - 1).max(1);
        let pts: Vec<(u64, u64)> = (0..c as u64)
            .map(|i| {
                let g = gcd(i, n);
                (i / g, n / g)
            })
            .collect();
        for q in &pts {
            let next = points.len();
            points.entry(*q).or_insert(next);
            if points.len() > MAX_MEMBERS {
                return Err(p.error(
                    &format!("{k}.count"),
                    format!(
                        "the counts make more than {MAX_MEMBERS} distinct members: sweep fewer \
                         or smaller counts"
                    ),
                ));
            }
        }
        per_count.push(pts);
    }
    let mut order: Vec<(u64, u64)> = points.keys().copied().collect();
    order.sort_by(|a, b| (a.0 as u128 * b.1 as u128).cmp(&(b.0 as u128 * a.1 as u128)));
    for (i, q) in order.iter().enumerate() {
        points.insert(*q, i);
    }
    let keep = per_count
        .iter()
        .map(|pts| pts.iter().map(|q| points[q]).collect())
        .collect();
    let values = order
        .iter()
        .map(|&(i, n)| range_point(from, to, ints, i, n))
        .collect();
    Ok((values, keep))
}

/// Sets the value at `path` inside `table` (the path exists: it was found there).
pub fn set_at(table: &mut toml::Table, path: &[PathSeg], value: Value) {
    let mut cur: &mut Value = match &path[0] {
        PathSeg::Key(k) => table.get_mut(k).expect("sweep path exists"),
        PathSeg::Index(_) => unreachable!("stage parameters are a table"),
    };
    for seg in &path[1..] {
        cur = match seg {
            PathSeg::Key(k) => cur.get_mut(k.as_str()).expect("sweep path exists"),
            PathSeg::Index(i) => cur.get_mut(*i).expect("sweep path exists"),
        };
    }
    *cur = value;
}

#[cfg(test)]
mod tests {
    use super::*;

    fn parse(src: &str, sets: &[&str]) -> Result<Pipeline, ConfigError> {
        let sets: Vec<String> = sets.iter().map(|s| s.to_string()).collect();
        Pipeline::parse(Path::new("p.toml"), src, &sets)
    }

    const SRC: &str = r#"
[pipeline]
name = "t"
output = "out/t"

[stages.select]
kind = "select"
inputs = ["simulate"]
alpha = { sweep = [1.0, 0.7] }

[stages.simulate]
kind = "simulate"
column = { height = { from = 0.2, to = 0.4, count = 3 } }
"#;

    #[test]
    fn stages_come_in_dependency_order_with_axes() {
        let p = parse(SRC, &[]).unwrap();
        let names: Vec<&str> = p.stages.iter().map(|s| s.name.as_str()).collect();
        assert_eq!(names, ["simulate", "select"]);
        let ax = &p.stages[0].axes[0];
        assert_eq!(ax.label, "column_height");
        assert_eq!(ax.role, Role::Member);
        assert_eq!(
            ax.values,
            vec![
                vec![Value::Float(0.2)],
                vec![Value::Float(0.3)],
                vec![Value::Float(0.4)]
            ]
        );
        assert_eq!(p.stages[1].axes[0].role, Role::Variant);
    }

    #[test]
    fn a_ramp_target_is_a_target_and_its_values_may_sweep() {
        // `from` and `to` are the ramp's heights here, not a range sweep.
        let ramp = "stages.select.target={ preset = \"ramp\", from = 0.12, to = 0.24 }";
        let p = parse(SRC, &[ramp]).unwrap();
        assert_eq!(p.stages[1].axes.len(), 1, "only alpha sweeps");
        let t = &p.stages[1].params["target"];
        assert_eq!(t["from"], Value::Float(0.12));
        assert_eq!(t["to"], Value::Float(0.24));
        let swept =
            "stages.select.target={ preset = \"ramp\", from = 0.1, to = { sweep = [0.2, 0.3] } }";
        let p = parse(SRC, &[swept]).unwrap();
        let ax = p.stages[1]
            .axes
            .iter()
            .find(|a| a.label == "target_to")
            .unwrap();
        assert_eq!(
            ax.values,
            [vec![Value::Float(0.2)], vec![Value::Float(0.3)]]
        );
    }

    #[test]
    fn overrides_replace_values_and_may_sweep() {
        let p = parse(SRC, &["stages.select.alpha=0.4"]).unwrap();
        assert!(p.stages[1].axes.is_empty());
        assert_eq!(p.stages[1].params["alpha"], Value::Float(0.4));
        let p = parse(SRC, &["stages.select.alpha={ sweep = [0.1, 0.2, 0.3] }"]).unwrap();
        assert_eq!(p.stages[1].axes[0].values.len(), 3);
        let p = parse(SRC, &["stages.select.method=optimal"]).unwrap();
        assert_eq!(
            p.stages[1].params["method"],
            Value::String("optimal".into())
        );
    }

    #[test]
    fn an_override_that_opens_toml_syntax_must_parse() {
        for arg in [
            "stages.select.alpha={ sweep = [0.2, ",
            "stages.select.alpha=[0.2,",
            "stages.select.method=\"optimal",
        ] {
            let e = parse(SRC, &[arg]).unwrap_err();
            assert_eq!(e.location, format!("--set {arg}"));
            assert_eq!(e.key, arg.split_once('=').unwrap().0);
            assert!(e.message.contains("not valid TOML"), "{arg}: {}", e.message);
        }
        // A bare word stays a string, even one with brackets inside.
        let p = parse(SRC, &["stages.select.method=opt[imal"]).unwrap();
        assert_eq!(
            p.stages[1].params["method"],
            Value::String("opt[imal".into())
        );
    }

    #[test]
    fn an_unclosed_bracket_is_reported_where_it_opens() {
        // (source, where the error is reported (when it is the point), the bracket blamed)
        let cases = [
            // The parser stops at the next key or table; the error names the bracket.
            ("[a]\nx = { y = 1\nz = 2\n", "p.toml:2:5", Some('{')),
            ("x = [1.0, 0.5\n\n[stages]\n", "p.toml:1:5", Some('[')),
            ("x = [1,\n  [2, 3\n]\ny = 1\n", "p.toml:1:5", Some('[')),
            // Brackets in strings and comments do not count.
            (
                "s = \"a[{\" # ]{\nt = '''\n[\n'''\nx = [1,\ny = 2\n",
                "p.toml:5:5",
                Some('['),
            ),
            (
                "s = \"é\\\"[\"\nx = [\"ü\",\ny = 2\n",
                "p.toml:2:5",
                Some('['),
            ),
            // Brackets closed later are not blamed, whatever the parser found inside them.
            ("x = {\n  a = 1\n  b = 2\n}\n", "", None),
            ("x = {\n  a = 1,\n  a = 2,\n}\n", "", None),
            ("x = [\n  [1]\n  [2]\n]\n", "", None),
            ("x = [\n  \"a=1\"\n  \"b=2\",\n]\n", "", None),
            ("x = [1,\n \"\"\"\na = \\q\n\"\"\"]\n", "", None),
            // A comma missing inside an array spread over lines is the parser's to report.
            ("x = [\n  1\n  2\n]\n", "p.toml:3:3", None),
            ("x = \"open\ny = 1\n", "p.toml:1:10", None),
        ];
        for (src, location, blamed) in cases {
            let e = parse(src, &[]).unwrap_err();
            if !location.is_empty() {
                assert_eq!(e.location, location, "{src:?}: {}", e.message);
            }
            match blamed {
                Some(c) => assert!(
                    e.message.contains(&format!("this `{c}` is not closed")),
                    "{src:?}: {}",
                    e.message
                ),
                None => assert!(!e.message.contains("is not closed"), "{}", e.message),
            }
        }
    }

    #[test]
    fn a_pipeline_cut_anywhere_is_refused_without_a_panic() {
        for src in [
            include_str!("../pipelines/paper.toml"),
            include_str!("../pipelines/quick.toml"),
        ] {
            for (cut, _) in src.char_indices() {
                if let Err(e) = parse(&src[..cut], &[]) {
                    assert!(e.location.starts_with("p.toml"), "{}", e.location);
                    assert!(!e.message.is_empty());
                }
            }
        }
    }

    #[test]
    fn errors_name_file_line_and_key() {
        let e = parse(&SRC.replace("[1.0, 0.7]", "[]"), &[]).unwrap_err();
        assert_eq!(e.location, "p.toml:9:11");
        assert_eq!(e.key, "stages.select.alpha.sweep");
        assert!(e.message.contains("empty sweep"));
        let e = parse(
            &SRC.replace("inputs = [\"simulate\"]", "inputs = [\"simulat\"]"),
            &[],
        )
        .unwrap_err();
        assert_eq!(e.key, "stages.select.inputs[0]");
        assert!(e.message.contains("simulate"), "{}", e.message);
        let e = parse(SRC, &["stages.nope.alpha=1"]).unwrap_err();
        assert_eq!(e.location, "--set stages.nope.alpha=1");
        let e = parse(
            "[pipeline]\nname = \"x\"\n[stages.a]\nkind = \"grid\"\ninputs = [\"a\"]\n",
            &[],
        )
        .unwrap_err();
        assert!(e.message.contains("cycle"), "{}", e.message);
        // A cycle a `--set` made is blamed on it, whichever stage comes first.
        let two = "[pipeline]\nname = \"x\"\n[stages.a]\nkind = \"grid\"\ninputs = [\"b\"]\n\
                   [stages.b]\nkind = \"grid\"\n";
        let set = "stages.b.inputs=[\"a\"]";
        let e = parse(two, &[set]).unwrap_err();
        assert!(e.message.contains("cycle"), "{}", e.message);
        assert_eq!(e.location, "--set stages.b.inputs");
        assert_eq!(e.key, "stages.b.inputs");
        let e = parse("[pipeline\n", &[]).unwrap_err();
        assert!(e.location.starts_with("p.toml:1:"), "{e}");
    }

    #[test]
    fn zipped_sweeps_advance_together() {
        let p = parse(
            SRC,
            &[
                "stages.select.method={ sweep = [\"greedy\", \"optimal\"], zip = \"strategy\" }",
                "stages.select.align={ sweep = [\"none\", \"arrival\"], zip = \"strategy\" }",
            ],
        )
        .unwrap();
        let ax: Vec<&Axis> = p.stages[1]
            .axes
            .iter()
            .filter(|a| a.label == "strategy")
            .collect();
        assert_eq!(ax.len(), 1);
        assert_eq!(ax[0].paths.len(), 2);
        // Paths come in key order (align before method); values follow their paths.
        assert_eq!(ax[0].paths[0], vec![PathSeg::Key("align".into())]);
        assert_eq!(
            ax[0].values[1],
            vec![
                Value::String("arrival".into()),
                Value::String("optimal".into())
            ]
        );
        let e = parse(
            SRC,
            &[
                "stages.select.method={ sweep = [\"greedy\", \"optimal\"], zip = \"s\" }",
                "stages.select.align={ sweep = [\"none\"], zip = \"s\" }",
            ],
        )
        .unwrap_err();
        assert!(e.message.contains("same length"), "{e}");
    }

    fn path(keys: &[&str]) -> Vec<PathSeg> {
        keys.iter().map(|k| PathSeg::Key(k.to_string())).collect()
    }

    /// The heights of `SRC` swept from 0.2 to 0.4 at `count` (a number or a count sweep).
    fn heights(count: &str) -> Result<Pipeline, ConfigError> {
        parse(
            &SRC.replace("count = 3 }", &format!("count = {count} }}")),
            &[],
        )
    }

    #[test]
    fn a_swept_count_makes_one_member_per_point_and_keeps_each_counts_own() {
        let p = heights("{ sweep = [5, 9, 17] }").unwrap();
        let axes = &p.stages[0].axes;
        assert_eq!(axes.len(), 2);
        let (members, size) = (&axes[0], &axes[1]);
        assert_eq!(
            (members.label.as_str(), members.role),
            ("column_height", Role::Member)
        );
        assert_eq!(members.values.len(), 17, "17 points, not 5 + 9 + 17");
        assert_eq!((size.label.as_str(), size.role), ("members", Role::Variant));
        assert_eq!(size.paths, [path(&["column", "height", "count"])]);
        let size_values: Vec<&Value> = size.values.iter().map(|v| &v[0]).collect();
        assert_eq!(
            size_values,
            [&Value::Integer(5), &Value::Integer(9), &Value::Integer(17)]
        );
        let thin = size.thins.as_ref().unwrap();
        assert_eq!(thin.members, "column_height");
        assert_eq!(thin.keep[0], [0, 4, 8, 12, 16]);
        assert_eq!(thin.keep[1], (0..17).step_by(2).collect::<Vec<_>>());
        assert_eq!(thin.keep[2], (0..17).collect::<Vec<_>>());
        // Each count keeps exactly the values a plain `count = n` gives, bit for bit.
        for (k, n) in [5, 9, 17].into_iter().enumerate() {
            let plain = heights(&n.to_string()).unwrap();
            let kept: Vec<&Vec<Value>> = thin.keep[k].iter().map(|&i| &members.values[i]).collect();
            assert_eq!(
                kept,
                plain.stages[0].axes[0].values.iter().collect::<Vec<_>>()
            );
        }
        // `name` relabels the size; the counts need not nest, and their order is kept.
        let p = heights("{ sweep = [4, 3], name = \"size\" }").unwrap();
        let axes = &p.stages[0].axes;
        assert_eq!(axes[1].label, "size");
        assert_eq!(axes[0].values.len(), 5, "0, 1/3, 1/2, 2/3, 1");
        assert_eq!(
            axes[1].thins.as_ref().unwrap().keep,
            [vec![0, 1, 3, 4], vec![0, 2, 4]]
        );
    }

    /// The same point of two counts is the same double over any range: the fraction is
    /// computed first, and the nearest double of a rational does not depend on how it is
    /// written.
    #[test]
    fn the_same_point_of_two_counts_is_the_same_value_over_any_range() {
        let mut state = 0x2545_f491_u64;
        let mut next = || {
            state = state
                .wrapping_mul(6_364_136_223_846_793_005)
                .wrapping_add(1);
            (state >> 11) as f64 / (1u64 << 53) as f64
        };
        for _ in 0..300 {
            let (from, to) = (next() * 3.0 - 1.0, next() * 3.0 - 1.0);
            for (small, big) in [(5u64, 9u64), (9, 17), (3, 101), (6, 11)] {
                let (n, m) = (small - 1, big - 1);
                for i in 0..=n {
                    let a = range_point(from, to, false, i, n);
                    let b = range_point(from, to, false, i * (m / n), m);
                    assert_eq!(a, b, "{from}..{to}: point {i}/{n}");
                }
            }
        }
    }

    /// The fraction-first formula gives the shipped pipelines' members the values the
    /// formula before it (`from + (to - from) * i / (count - 1)`) gave, so their keys and
    /// caches stand.
    #[test]
    fn the_shipped_ranges_keep_their_values() {
        for (name, text) in [
            ("quick", include_str!("../pipelines/quick.toml")),
            ("paper", include_str!("../pipelines/paper.toml")),
        ] {
            let p = parse(text, &[]).unwrap();
            let doc: toml::Table = toml::from_str(text).unwrap();
            let range = &doc["stages"]["simulate"]["column"]["height"];
            let (from, to) = (
                range["from"].as_float().unwrap(),
                range["to"].as_float().unwrap(),
            );
            let count = range["count"].as_integer().unwrap() as usize;
            let before: Vec<Vec<Value>> = (0..count)
                .map(|i| {
                    let x = from + (to - from) * i as f64 / (count - 1) as f64;
                    vec![Value::Float(format!("{x:.11e}").parse::<f64>().unwrap())]
                })
                .collect();
            assert_eq!(
                p.stage("simulate").unwrap().axes[0].values,
                before,
                "{name}"
            );
        }
    }

    /// A point whose fraction is in lowest terms is computed as before the nested counts,
    /// bit for bit: a range through 0 keeps its exact 0 (not -1.1e-16 in its node id).
    #[test]
    fn a_range_through_zero_keeps_its_zero() {
        let p = heights_range(-1.0, 0.9, 20);
        assert_eq!(p[10], Value::Float(0.0));
        let old = |i: u64| {
            let x = -1.0 + 1.9 * i as f64 / 19.0;
            Value::Float(format!("{x:.11e}").parse::<f64>().unwrap())
        };
        for i in 0..20u64 {
            assert_eq!(p[i as usize], old(i), "point {i}");
        }
    }

    /// A database of one member is the same member whether `count = 1` or a swept count
    /// asks for it: `from` as written, even past the 12 digits the other points keep.
    #[test]
    fn one_member_is_from_as_written_however_it_is_asked_for() {
        let from = 0.123456789012345_f64;
        assert_eq!(heights_range(from, 0.4, 1), vec![Value::Float(from)]);
        let src = SRC.replace(
            "column = { height = { from = 0.2, to = 0.4, count = 3 } }",
            &format!(
                "column = {{ height = {{ from = {from:?}, to = 0.4, count = {{ sweep = [1, 3] }} }} }}"
            ),
        );
        let p = parse(&src, &[]).unwrap();
        let values = &p.stage("simulate").unwrap().axes[0].values;
        assert_eq!(values[0], vec![Value::Float(from)]);
        assert_eq!(values.len(), 3);
    }

    fn heights_range(from: f64, to: f64, count: usize) -> Vec<Value> {
        let src = SRC.replace(
            "column = { height = { from = 0.2, to = 0.4, count = 3 } }",
            &format!("column = {{ height = {{ from = {from:?}, to = {to:?}, count = {count} }} }}"),
        );
        let p = parse(&src, &[]).unwrap();
        p.stage("simulate").unwrap().axes[0]
            .values
            .iter()
            .map(|v| v[0].clone())
            .collect()
    }

    #[test]
    fn nothing_is_zipped_to_a_database_size() {
        let src = SRC.replace(
            "column = { height = { from = 0.2, to = 0.4, count = 3 } }",
            "column = { height = { from = 0.2, to = 0.4, count = { sweep = [2, 3] } } }\n\
             l0 = { sweep = [0.01, 0.02], zip = \"members\" }",
        );
        let e = parse(&src, &[]).unwrap_err();
        assert!(e.to_string().contains("stages.simulate.l0.zip"), "{e}");
        assert!(e.to_string().contains("database size"), "{e}");
        assert!(e.location.starts_with("p.toml:"), "{}", e.location);
    }

    #[test]
    fn bad_swept_counts_are_located() {
        let line = SRC.lines().position(|l| l.starts_with("column =")).unwrap() + 1;
        for (count, key, says) in [
            (
                "{ sweep = [5, 2.5] }",
                "count.sweep[1]",
                "2.5 is not a member count",
            ),
            ("{ sweep = [0, 5] }", "count.sweep[0]", "from 1 to 100000"),
            (
                "{ sweep = [5, 100001] }",
                "count.sweep[1]",
                "from 1 to 100000",
            ),
            (
                "{ sweep = [\"5\"] }",
                "count.sweep[0]",
                "not a member count",
            ),
            (
                "{ sweep = [5, 9, 5] }",
                "count.sweep[2]",
                "the count 5 appears twice",
            ),
            ("{ sweep = [] }", "count.sweep", "empty sweep"),
            ("{ sweep = 5 }", "count.sweep", "a list of member counts"),
            (
                "{ from = 3, to = 9, count = 2 }",
                "count.count",
                "unknown key in a swept count",
            ),
            (
                "{ sweep = [5], name = \"a b\" }",
                "count.name",
                "a label of letters",
            ),
            ("{ }", "count", "a whole number, or a sweep of them"),
            ("2.5", "count", "a whole number, or a sweep of them"),
        ] {
            let e = heights(count).unwrap_err();
            assert_eq!(
                e.key,
                format!("stages.simulate.column.height.{key}"),
                "{count}"
            );
            assert!(
                e.location.starts_with(&format!("p.toml:{line}:")),
                "{count}: {e}"
            );
            assert!(e.message.contains(says), "{count}: {e}");
        }
        // The size of a database needs a database: a member sweep, unzipped.
        let swept = "{ from = 0.2, to = 0.4, count = { sweep = [3, 5] }";
        let e = parse(
            &SRC.replace(
                "height = { from = 0.2, to = 0.4, count = 3 }",
                &format!("height = {swept}, role = \"variant\" }}"),
            ),
            &[],
        )
        .unwrap_err();
        assert_eq!(e.key, "stages.simulate.column.height.count");
        assert!(e.message.contains("needs a member sweep"), "{e}");
        let e = parse(
            &SRC.replace(
                "height = { from = 0.2, to = 0.4, count = 3 }",
                &format!("height = {swept}, zip = \"z\" }}"),
            ),
            &[],
        )
        .unwrap_err();
        assert_eq!(e.key, "stages.simulate.column.height.zip");
        let e = parse(
            SRC,
            &["stages.select.alpha={ from = 0.2, to = 1, count = { sweep = [3, 5] } }"],
        )
        .unwrap_err();
        assert_eq!(e.location, "--set stages.select.alpha");
        assert!(e.message.contains("needs a member sweep"), "{e}");
        // Two sizes of one pipeline need two labels.
        let e = parse(
            &SRC.replace("0.4, count = 3 }", "0.4, count = { sweep = [3, 5] } }, width = { from = 0.1, to = 0.2, count = { sweep = [2, 3] } }"),
            &[],
        )
        .unwrap_err();
        assert!(e.message.contains("the sweep label `members`"), "{e}");
    }

    #[test]
    fn outputs_must_stay_relative() {
        for bad in ["/tmp/x", "../x", "out/../../x"] {
            let src = SRC.replace("out/t", bad);
            let e = parse(&src, &[]).unwrap_err();
            assert_eq!(e.key, "pipeline.output", "{bad}");
        }
    }
}
