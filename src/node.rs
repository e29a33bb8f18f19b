//! What a node is, as kinds, the engine and reports see it, below both: stage kinds name their
//! files from it and never import the engine.

/// What a node is, for kinds and reports.
#[derive(Debug, Clone, PartialEq)]
pub struct NodeMeta {
    /// Readable, stable id, e.g. `select[alpha=0.7]`.
    pub id: String,
    /// Stage name.
    pub stage: String,
    /// Axis label and value text of every sweep the node is indexed by, in axis order.
    pub coords: Vec<(String, String)>,
    /// Where each of `coords`' sweeps is declared, in the same order.
    pub sweeps: Vec<SweepSite>,
    /// Directory name of the node's variant (its variant axes only), e.g. `alpha-0.7`;
    /// `default` when it has none. Safe as a file name.
    pub variant: String,
    /// Directory name of its member axes, e.g. `column_height-0.35`; empty when none.
    pub member: String,
}

/// Where a sweep is declared: for messages that point at it.
#[derive(Debug, Clone, PartialEq)]
pub struct SweepSite {
    /// The stage that sweeps it.
    pub stage: String,
    /// Full dotted key of each swept parameter (several for sweeps zipped together), e.g.
    /// `stages.simulate.l0`.
    pub keys: Vec<String>,
}

/// Where a kind keeps what it computes inside a node and may reuse in other nodes and runs,
/// by a key it derives from that work's own inputs (today the warp registrations of
/// `mesh`): the cache, for the engine's nodes. What it returns is what was put under the key,
/// verified, or nothing; it never changes a node's output, only how long it takes.
pub trait AuxStore: Sync {
    /// The bytes stored under `key`, if any and intact.
    fn get(&self, key: &[u8; 32]) -> Option<Vec<u8>>;
    /// Stores `raw` under `key` (best effort: a store that cannot write keeps nothing).
    fn put(&self, key: &[u8; 32], raw: &[u8]);
}

/// An [`AuxStore`] that keeps nothing.
pub struct NoAux;

impl AuxStore for NoAux {
    fn get(&self, _key: &[u8; 32]) -> Option<Vec<u8>> {
        None
    }
    fn put(&self, _key: &[u8; 32], _raw: &[u8]) {}
}

/// The sweep values of a node id, `grid[column_height=0.3]` → `column_height=0.3`; `None`
/// for a node of no sweep.
pub fn id_values(id: &str) -> Option<&str> {
    id.split_once('[')
        .map(|(_, values)| values.strip_suffix(']').unwrap_or(values))
}

/// Keeps letters, digits, `.`, `=`, `-` and `_`; anything else becomes `_`. Never yields `..`
/// or an empty name.
pub fn sanitize(s: &str) -> String {
    let mut out: String = s
        .chars()
        .map(|c| {
            if c.is_ascii_alphanumeric() || ".=-_".contains(c) {
                c
            } else {
                '_'
            }
        })
        .collect();
    while out.contains("..") {
        out = out.replace("..", "_");
    }
    if out.is_empty() || out == "." {
        out = "_".into();
    }
    out
}
