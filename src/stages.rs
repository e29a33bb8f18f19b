//! Stage kinds: thin adapters between the engine and the pure kernels.
//!
//! A kind declares its input ports, checks its parameters into a typed struct (kept with the
//! canonical JSON the node key hashes, as [`Params`]), runs its kernel on decoded inputs, and lists the
//! files ([`Artifact`]s) its output shows as. Kinds never touch the file system or the cache:
//! the engine decodes inputs (all before `run`, or one at a time through [`Ctx::upstream`]
//! for a port the kind streams), stores outputs and writes artifacts.
//!
//! | kind | inputs | output | stored |
//! |---|---|---|---|
//! | `simulate` | none | particle frames of one member | yes |
//! | `grid` | simulate (map) | density frames, eq. 3 | yes (see below) |
//! | `features` | grid (gather) | heights, H (eq. 4), D (eq. 5) | yes |
//! | `sdf` | grid (map) | signed distance frames | yes |
//! | `select` | features (map) | slice assignment (eqs. 6–8) | yes |
//! | `mesh` | select (map), sdf (gather) | an index of the per-frame meshes, a few preview meshes (the files stream) | yes |
//! | `render` | mesh (map), select (map) | preview pictures | yes |
//! | `report` | render (all) | composite picture, metric tables | yes |
//! | `compare` | simulate, features or sdf (all) | errors of resolution variants | yes |
//!
//! Any stage can be made ephemeral in its pipeline with `ephemeral = true`: its digest is
//! recorded but its output is not stored, and it is recomputed from its inputs whenever a
//! dependent needs it. That suits outputs that are large and cheap to recompute, such as `grid`
//! when disk is short; the shipped pipelines store everything, because adding a member would
//! otherwise recompute every other member's grid for the `features` gather.

mod compare;
mod database;
pub mod facts;
mod mesh;
mod render;
mod select;
mod simulate;

use std::any::Any;
use std::path::PathBuf;
use std::sync::Arc;

use serde::{Deserialize, Serialize, de::DeserializeOwned};

use crate::node::NodeMeta;
use crate::params::Invalid;

pub use database::Density;
pub use facts::{Conflict, Facts, PlanCtx};
pub use mesh::{MeshIndex, members_used as mesh_members_used, one_frame as mesh_one_frame};
pub use render::{ImageSet, VariantSummary};

/// How a port combines upstream nodes.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum PortMode {
    /// One node per compatible upstream node.
    Map,
    /// One node per group of upstream nodes differing only in member axes.
    Gather,
    /// Every upstream node.
    All,
}

impl PortMode {
    /// The byte the node key hashes for this mode.
    pub fn tag(self) -> u8 {
        match self {
            PortMode::Map => 0,
            PortMode::Gather => 1,
            PortMode::All => 2,
        }
    }
}

/// An input port.
#[derive(Debug)]
pub struct Port {
    /// Name used in messages.
    pub name: &'static str,
    /// Kinds accepted upstream.
    pub kinds: &'static [&'static str],
    /// How upstream nodes combine.
    pub mode: PortMode,
}

/// A node's output, as stored (MessagePack of this enum).
#[derive(Debug, Clone, Serialize, Deserialize)]
pub enum Output {
    /// `simulate`.
    Simulation(Box<crate::mps::Simulation>),
    /// `grid`.
    Density(Box<Density>),
    /// `features`.
    Database(Box<crate::features::Database>),
    /// `sdf`.
    Sdf(Box<crate::field::Fields>),
    /// `select`.
    Selection(Box<crate::selection::Selection>),
    /// `mesh`.
    Meshes(Box<MeshIndex>),
    /// `render` and `report`.
    Images(Box<ImageSet>),
    /// `compare`.
    Comparison(Box<crate::study::Comparison>),
    /// `dissimilarity`.
    Tile(Box<crate::features::tiles::PairTile>),
}

impl Output {
    /// Serialized bytes (what the digest is taken over).
    pub fn encode(&self) -> Vec<u8> {
        rmp_serde::to_vec(self).expect("outputs serialize")
    }

    /// Decodes bytes written by [`Output::encode`].
    pub fn decode(bytes: &[u8]) -> Result<Output, String> {
        rmp_serde::from_slice(bytes).map_err(|e| e.to_string())
    }
}

/// A failed node.
#[derive(Debug, thiserror::Error)]
#[error("{0}")]
pub struct StageError(pub String);

/// A file an output shows as, relative to the pipeline's output directory.
#[derive(Debug, Clone)]
pub struct Artifact {
    /// Relative path (made of sanitized node names only).
    pub path: PathBuf,
    /// Contents.
    pub bytes: Vec<u8>,
}

impl Artifact {
    /// An artifact at `path`.
    pub fn new(path: impl Into<PathBuf>, bytes: impl Into<Vec<u8>>) -> Artifact {
        Artifact {
            path: path.into(),
            bytes: bytes.into(),
        }
    }
}

/// What a kind sees of the node it runs for.
pub struct Ctx<'a> {
    /// The node.
    pub node: &'a NodeMeta,
    /// The upstream nodes per port.
    pub inputs: Vec<Vec<&'a NodeMeta>>,
    /// Reports progress (done, total) of a long node.
    pub progress: &'a (dyn Fn(u64, u64) + Sync),
    /// Compute seconds the store recorded for the node with this id plus everything upstream
    /// of it (the cost of producing it from nothing); `None` when unknown. Given to
    /// [`Kind::artifacts`] only (always `None` in [`Kind::run`]): outputs must not depend on
    /// timings, files may report them.
    pub upstream_seconds: &'a (dyn Fn(&str) -> Option<f64> + Sync),
    /// Where the kind may keep work for reuse by other nodes and runs, by a key of that
    /// work's own inputs (the cache; [`crate::node::NoAux`] where there is none).
    pub aux: &'a dyn crate::node::AuxStore,
    /// The inputs of the ports the kind streams ([`Kind::streams_port`]), decoded one at a
    /// time when asked; their entries in `run`'s `inputs` are empty.
    pub upstream: &'a dyn Upstream,
}

/// A node's inputs handed over one at a time, for the ports its kind streams: each load
/// decodes (or finds in memory) one upstream output, and nothing keeps it once the kind
/// drops it, so a gather of many members holds only the ones in use.
pub trait Upstream: Sync {
    /// The output of input `k` of `port`.
    fn load(&self, port: usize, k: usize) -> Result<Arc<Output>, StageError>;
}

/// Inputs already decoded, as an [`Upstream`] (tests, and callers that hold them).
pub struct Decoded<'a>(pub &'a [Vec<Arc<Output>>]);

impl Upstream for Decoded<'_> {
    fn load(&self, port: usize, k: usize) -> Result<Arc<Output>, StageError> {
        self.0
            .get(port)
            .and_then(|p| p.get(k))
            .cloned()
            .ok_or_else(|| StageError(format!("internal: no input {k} on port {port}")))
    }
}

/// Where a kind that streams its files ([`Kind::streams_files`]) sends them: the engine writes
/// each one into the output directory at once (atomically, tracked in the node's manifest), so
/// neither the kind nor the engine holds them all. Callable from several threads.
pub trait ArtifactSink: Sync {
    /// Writes one file.
    fn write(&self, artifact: Artifact) -> Result<(), StageError>;
    /// Records something the user should know that is not an error (a tracing warning and a
    /// line in the node's record of the run report), e.g. an external program is missing.
    fn notice(&self, text: String);
    /// Records that the optional external `program` was not found, with the notice to show.
    /// The engine keeps both with the node's files: while the files stand the notice is shown
    /// again, and once `program` is on the `PATH` the files are written again (so installing
    /// POV-Ray later renders the pictures a run skipped).
    fn program_missing(&self, program: &str, text: String) {
        let _ = program;
        self.notice(text);
    }
}

/// A stage kind.
pub trait Kind: Sync {
    /// The kind's name in pipeline files.
    fn name(&self) -> &'static str;
    /// Bumped whenever the kind's code changes its results; part of every node key.
    fn version(&self) -> u32;
    /// Input ports, in the order of the stage's `inputs`.
    fn ports(&self) -> &'static [Port];
    /// True when outputs are not worth storing: the digest is recorded, the blob is not.
    fn ephemeral(&self) -> bool {
        false
    }
    /// True when the kind reads port `port`'s inputs through [`Ctx::upstream`], one at a time,
    /// instead of all decoded in `run`'s `inputs` (where that port's list is then empty).
    fn streams_port(&self, _port: usize) -> bool {
        false
    }
    /// Parses and validates parameters; returns the canonical form the key hashes.
    fn check(&self, params: &toml::Value) -> Result<Params, Invalid>;
    /// Checks the canonical parameters against the kinds of the stages feeding each port (for
    /// a port that accepts several kinds), when the graph is built.
    fn check_inputs(&self, _params: &Params, _input_kinds: &[&str]) -> Result<(), Invalid> {
        Ok(())
    }
    /// Derives what plan time knows of the node's output ([`Facts`]: tank, grid, frame
    /// counts…) from its canonical parameters and its inputs' facts (per port, in the order
    /// of `ctx.inputs`), and refuses parameters that contradict them with a [`Conflict`].
    /// Called when the graph is built, node by node in dependency order; the facts are never
    /// hashed. The default knows nothing and checks nothing.
    fn facts(
        &self,
        _ctx: &PlanCtx,
        _params: &Params,
        _inputs: &[Vec<&Facts>],
    ) -> Result<Facts, Conflict> {
        Ok(Facts::default())
    }
    /// Computes the output.
    fn run(
        &self,
        ctx: &Ctx,
        params: &Params,
        inputs: &[Vec<Arc<Output>>],
    ) -> Result<Output, StageError>;
    /// True when [`Kind::artifacts`] writes files, so the engine must decode the output to
    /// materialize them.
    fn writes_files(&self) -> bool {
        true
    }
    /// Version of the code that draws the kind's files from its output (its pictures' lettering
    /// and layout, say), apart from [`Kind::version`]: bumping it rewrites the files of every
    /// existing output directory from the cached outputs, which are neither recomputed nor
    /// given new keys. Output directories written before a kind had one hold version 0.
    ///
    /// Most kinds' files are pictures drawn from their output, so the default is the shared
    /// drawing's version; a kind whose files are something else says its own.
    fn files_version(&self) -> u32 {
        crate::render::DRAWING_VERSION
    }
    /// Files written into the output directory for this output.
    fn artifacts(
        &self,
        _ctx: &Ctx,
        _params: &Params,
        _output: &Output,
    ) -> Result<Vec<Artifact>, StageError> {
        Ok(Vec::new())
    }
    /// True when the kind's files are too large to hold as a list: the engine then calls
    /// [`Kind::run_streaming`] to compute, which writes the files while computing, and
    /// [`Kind::stream_artifacts`] with the node's decoded inputs when a stored output's files
    /// must be written again. The output itself may then be a small index of the files.
    fn streams_files(&self) -> bool {
        false
    }
    /// Computes the output and sends its files to `sink` as they are made (streaming kinds).
    fn run_streaming(
        &self,
        ctx: &Ctx,
        params: &Params,
        inputs: &[Vec<Arc<Output>>],
        sink: &dyn ArtifactSink,
    ) -> Result<Output, StageError> {
        let out = self.run(ctx, params, inputs)?;
        self.stream_artifacts(ctx, params, &out, inputs, sink)?;
        Ok(out)
    }
    /// Sends the files of a computed `output` to `sink`; streaming kinds may rebuild them
    /// from `inputs` (the node's decoded inputs; empty for kinds that do not stream).
    fn stream_artifacts(
        &self,
        ctx: &Ctx,
        params: &Params,
        output: &Output,
        _inputs: &[Vec<Arc<Output>>],
        sink: &dyn ArtifactSink,
    ) -> Result<(), StageError> {
        for a in self.artifacts(ctx, params, output)? {
            sink.write(a)?;
        }
        Ok(())
    }
    /// The open formats `wavedb export` writes this kind's output in, each with its writer.
    fn exporters(&self) -> &'static [Exporter] {
        &[]
    }
    /// The names of [`Kind::exporters`].
    fn export_formats(&self) -> Vec<&'static str> {
        self.exporters().iter().map(|e| e.format).collect()
    }
    /// Writes the output in `format`, one of [`Kind::exporters`]; paths relative to the
    /// `--out` directory.
    fn export(&self, output: &Output, format: &str) -> Result<Vec<Artifact>, StageError> {
        match self.exporters().iter().find(|e| e.format == format) {
            Some(e) => (e.write)(output),
            None => Err(unknown_format(self.name(), &self.export_formats(), format)),
        }
    }
}

/// One format `wavedb export` writes: its name and its writer.
pub struct Exporter {
    /// The `--format` value.
    pub format: &'static str,
    /// The files, from the node's output.
    pub write: fn(&Output) -> Result<Vec<Artifact>, StageError>,
}

static KINDS: &[&dyn Kind] = &[
    &simulate::Simulate,
    &database::Grid,
    &database::Features,
    &database::Dissimilarity,
    &database::Sdf,
    &select::Select,
    &mesh::MeshKind,
    &render::Render,
    &render::Report,
    &compare::Compare,
];

/// The kind named `name`.
pub fn kind(name: &str) -> Option<&'static dyn Kind> {
    KINDS.iter().copied().find(|k| k.name() == name)
}

/// Names of all kinds.
pub fn kind_names() -> Vec<&'static str> {
    KINDS.iter().map(|k| k.name()).collect()
}

/// A node's parameters, checked once by its kind ([`Kind::check`]): the typed value the kind
/// computes with, and its canonical JSON, which the node key hashes and `explain` compares.
/// Kinds read the typed value with [`Params::get`]; nothing decodes the JSON again.
#[derive(Clone)]
pub struct Params {
    canonical: serde_json::Value,
    typed: Arc<dyn Any + Send + Sync>,
}

impl Params {
    /// Parameters whose typed value is `t`.
    pub fn new<T: Serialize + Any + Send + Sync>(t: T) -> Params {
        Params {
            canonical: serde_json::to_value(&t).expect("parameters serialize"),
            typed: Arc::new(t),
        }
    }

    /// The canonical form: what the key hashes.
    pub fn canonical(&self) -> &serde_json::Value {
        &self.canonical
    }

    /// The typed value. The engine hands a kind only parameters its own `check` made, so the
    /// error fires only on a bug.
    pub fn get<T: Any>(&self) -> Result<&T, StageError> {
        self.typed.downcast_ref().ok_or_else(|| {
            StageError(format!(
                "internal: parameters are not a `{}`",
                std::any::type_name::<T>()
            ))
        })
    }
}

impl std::fmt::Debug for Params {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        self.canonical.fmt(f)
    }
}

impl PartialEq for Params {
    fn eq(&self, other: &Params) -> bool {
        self.canonical == other.canonical
    }
}

/// Deserializes `params` into `T` (unknown keys and wrong types are reported with their key
/// path) and validates it: the one place a stage's parameters are decoded.
pub fn typed<T: DeserializeOwned + Serialize + Any + Send + Sync>(
    params: &toml::Value,
    validate: impl Fn(&T) -> Result<(), Invalid>,
) -> Result<Params, Invalid> {
    let t: T = serde_path_to_error::deserialize(params.clone()).map_err(|e| {
        let path = e.path().to_string();
        let path = if path == "." { String::new() } else { path };
        Invalid::new(path, plain(&one_line(&e.into_inner().to_string())))
    })?;
    validate(&t)?;
    Ok(Params::new(t))
}

/// serde's message on one line: without the "in `key`" line it may end with (the path says
/// that already), and with a quoted value's line breaks written `\n`, as a pipeline file
/// writes them, so that a value with a line break is shown whole.
fn one_line(msg: &str) -> String {
    let msg = msg.trim();
    let msg = match msg.rsplit_once('\n') {
        Some((head, last)) if last.starts_with("in `") && last.ends_with('`') => head,
        _ => msg,
    };
    msg.trim().replace('\r', "\\r").replace('\n', "\\n")
}

/// serde's message in the pipeline's words: what a value must be rather than a Rust type
/// (`invalid type: string "high", expected f64` → `must be a number, got string "high"`), and
/// for an unknown key the known key it most resembles.
fn plain(msg: &str) -> String {
    if let Some(rest) = msg.strip_prefix("unknown field `")
        && let Some((field, known)) = rest.split_once("`, expected ")
    {
        let names: Vec<&str> = known.split('`').skip(1).step_by(2).collect();
        let nearest = names
            .iter()
            .map(|n| (strsim::jaro_winkler(field, n), *n))
            .filter(|(score, _)| *score >= 0.8)
            .max_by(|a, b| a.0.total_cmp(&b.0));
        return match nearest {
            Some((_, n)) => format!("{msg}: did you mean `{n}`?"),
            None => msg.to_string(),
        };
    }
    let Some((head, ty)) = msg.rsplit_once(", expected ") else {
        return msg.to_string();
    };
    let whole = |lo: i128, hi: i128| format!("a whole number from {lo} to {hi}");
    let want = match ty {
        "f64" | "f32" => "a number".to_string(),
        // Past these, a count or an index is not a typo of a small value anyway.
        "usize" | "u64" => "a whole number ≥ 0".to_string(),
        "u32" => whole(0, u32::MAX.into()),
        "u16" => whole(0, u16::MAX.into()),
        "u8" => whole(0, u8::MAX.into()),
        "i64" | "isize" => "a whole number".to_string(),
        "i32" => whole(i32::MIN.into(), i32::MAX.into()),
        "i16" => whole(i16::MIN.into(), i16::MAX.into()),
        "i8" => whole(i8::MIN.into(), i8::MAX.into()),
        "a boolean" => "true or false".to_string(),
        _ => return msg.to_string(),
    };
    let got = ["invalid type: ", "invalid value: "]
        .iter()
        .find_map(|p| head.strip_prefix(p))
        .unwrap_or(head);
    format!("must be {want}, got {got}")
}

/// A kind with no parameters accepts only an empty table.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq, Default)]
#[serde(deny_unknown_fields)]
pub struct NoParams {}

/// The error for an export format outside a kind's [`Kind::export_formats`] (the CLI checks the
/// list before calling [`Kind::export`]; this answers library callers the same way).
fn unknown_format(kind: &str, formats: &[&str], format: &str) -> StageError {
    let formats: Vec<String> = formats.iter().map(|f| format!("`{f}`")).collect();
    StageError(format!(
        "kind `{kind}` exports {}, not `{format}`",
        formats.join(" or ")
    ))
}

/// Typed views of an [`Output`], one per variant: the variant's value, or an internal error
/// naming what was expected and what came. Plan time checks every input's kind
/// ([`Kind::check_inputs`]), so the error only fires on a bug in the engine.
macro_rules! output_views {
    ($($(#[$doc:meta])* $view:ident => $variant:ident($ty:ty);)*) => {
        impl Output {
            $(
                $(#[$doc])*
                pub fn $view(&self) -> Result<&$ty, StageError> {
                    match self {
                        Output::$variant(v) => Ok(v),
                        other => Err(StageError(format!(
                            "internal: expected output `{}`, got `{}`",
                            stringify!($variant),
                            other.variant_name()
                        ))),
                    }
                }
            )*

            /// The variant's name, for messages.
            fn variant_name(&self) -> &'static str {
                match self {
                    $(Output::$variant(_) => stringify!($variant),)*
                }
            }
        }
    };
}

output_views! {
    /// The `simulate` output.
    simulation => Simulation(crate::mps::Simulation);
    /// The `grid` output.
    density => Density(Density);
    /// The `features` output.
    database => Database(crate::features::Database);
    /// The `sdf` output.
    sdf => Sdf(crate::field::Fields);
    /// The `select` output.
    selection => Selection(crate::selection::Selection);
    /// The `mesh` output.
    meshes => Meshes(MeshIndex);
    /// The `render` and `report` output.
    images => Images(ImageSet);
    /// The `compare` output.
    comparison => Comparison(crate::study::Comparison);
    /// The `dissimilarity` output.
    tile => Tile(crate::features::tiles::PairTile);
}

#[cfg(test)]
mod export_tests {
    use super::*;

    #[test]
    fn an_unknown_format_lists_the_kinds_formats() {
        let msg = |k: &str| {
            let kind = kind(k).unwrap();
            unknown_format(kind.name(), &kind.export_formats(), "x").to_string()
        };
        assert_eq!(
            msg("features"),
            "kind `features` exports `json` or `csv`, not `x`"
        );
        assert_eq!(
            msg("simulate"),
            "kind `simulate` exports `csv` or `vtk`, not `x`"
        );
        assert_eq!(msg("grid"), "kind `grid` exports `vtk`, not `x`");
        assert_eq!(msg("compare"), "kind `compare` exports `csv`, not `x`");
    }

    #[test]
    fn checked_parameters_hand_on_the_value_check_made() {
        let grid = kind("grid").unwrap();
        let p = grid.check(&toml::from_str("cell = 2.5").unwrap()).unwrap();
        let typed: &crate::field::grid::GridParams = p.get().unwrap();
        assert_eq!(typed.cell, 2.5);
        assert_eq!(p.canonical(), &serde_json::to_value(typed).unwrap());
        assert_eq!(
            p.get::<NoParams>().unwrap_err().to_string(),
            "internal: parameters are not a `wavedb::stages::NoParams`"
        );
    }

    #[test]
    fn an_output_view_of_another_variant_says_what_came() {
        let images = Output::Images(Box::new(ImageSet {
            files: vec![("a.png".into(), serde_bytes::ByteBuf::from(vec![1u8]))],
            thumbs: vec![],
            summary: None,
        }));
        assert_eq!(images.images().unwrap().files[0].0, "a.png");
        assert_eq!(
            images.selection().unwrap_err().to_string(),
            "internal: expected output `Selection`, got `Images`"
        );
    }
}

#[cfg(test)]
mod plain_tests {
    use super::{one_line, plain, typed};

    #[test]
    fn serde_messages_say_what_a_value_must_be() {
        assert_eq!(
            plain("invalid type: string \"high\", expected f64"),
            "must be a number, got string \"high\""
        );
        assert_eq!(
            plain("invalid type: floating point `2.5`, expected usize"),
            "must be a whole number ≥ 0, got floating point `2.5`"
        );
        assert_eq!(
            plain("invalid value: integer `-1`, expected usize"),
            "must be a whole number ≥ 0, got integer `-1`"
        );
        // Too large for its type: the message gives the range, not only the sign.
        assert_eq!(
            plain("invalid value: integer `5000000000`, expected u32"),
            "must be a whole number from 0 to 4294967295, got integer `5000000000`"
        );
        assert_eq!(
            plain("unknown field `alhpa`, expected one of `section`, `width`, `alpha`"),
            "unknown field `alhpa`, expected one of `section`, `width`, `alpha`: did you mean `alpha`?"
        );
        // Nothing near: no guess.
        assert_eq!(
            plain("unknown field `zzz`, expected one of `section`, `alpha`"),
            "unknown field `zzz`, expected one of `section`, `alpha`"
        );
        // Messages serde words for people already stay.
        let v = "unknown variant `fast`, expected `greedy` or `optimal`";
        assert_eq!(plain(v), v);
    }

    #[test]
    fn a_value_with_a_line_break_is_shown_whole() {
        #[derive(serde::Deserialize, serde::Serialize)]
        #[serde(rename_all = "lowercase")]
        enum Method {
            Greedy,
            Optimal,
        }
        #[derive(serde::Deserialize, serde::Serialize)]
        struct P {
            #[allow(dead_code)]
            method: Method,
        }
        let v: toml::Value = toml::from_str("method = \"opt\\nimal\"").unwrap();
        let e = typed::<P>(&v, |_| Ok(())).expect_err("refused");
        assert_eq!(e.path, "method");
        assert_eq!(
            e.message,
            "unknown variant `opt\\nimal`, expected `greedy` or `optimal`"
        );
        assert_eq!(
            one_line("invalid type: string \"a\", expected f64\nin `select.alpha`\n"),
            "invalid type: string \"a\", expected f64"
        );
    }
}
