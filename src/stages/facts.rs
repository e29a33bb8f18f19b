//! Plan-time facts: what can be known of a node's output before anything runs, so that a
//! parameter that is valid alone but contradicts an upstream node's parameters is refused when
//! the graph is built (exit code 2, nothing computed), not when the node runs.
//!
//! Each kind derives its node's [`Facts`] from its canonical parameters and its inputs' facts
//! ([`super::Kind::facts`]); the engine calls it node by node in dependency order, so a kind
//! two levels below `simulate` still sees the tank, the particle spacing and the frame count
//! (kinds that keep their input's frames pass those facts on). A kind that finds a
//! contradiction returns a [`Conflict`]: its own key, a message naming the upstream value and
//! what to do, and the [`Source`]s of the upstream values, which the engine locates in the
//! pipeline file.
//!
//! Facts are never hashed: node keys depend on parameters and input digests only. They are
//! best effort: a kind that knows nothing returns [`Facts::default`], and every check skips
//! what it cannot see; the checks when a node runs stay as a second line of defence.

use crate::field::Grid2;
use crate::node::NodeMeta;

/// Where an upstream value comes from: the node and the full dotted key of its parameter.
#[derive(Debug, Clone, PartialEq)]
pub struct Source {
    /// Node id, e.g. `simulate[column_height=0.3]`.
    pub node: String,
    /// Full key, e.g. `stages.simulate.tank.length`.
    pub key: String,
}

/// What plan time knows of one `simulate` node's scene (and so of every output that keeps its
/// frames: grids, databases, distance fields).
#[derive(Debug, Clone, PartialEq)]
pub struct SceneFacts {
    /// The `simulate` node.
    pub node: String,
    /// Its stage name.
    pub stage: String,
    /// Particle spacing l0, m.
    pub l0: f64,
    /// The tank as simulated: each side rounded to a whole number of l0 (at least 4), as the
    /// solver's lattice does ([`crate::mps::Simulation::tank`]).
    pub tank: [f64; 2],
    /// Simulated time, s.
    pub duration: f64,
    /// Output frames stored: the `frames` intervals plus the initial frame.
    pub frames: usize,
    /// Gravitational acceleration, m/s².
    pub gravity: f64,
    /// The water column as released (width, height), m: the lattice sites whose centres lie
    /// inside the declared column and the tank, times l0, which is what a run measures from
    /// its particles.
    pub column: [f64; 2],
    /// Still-water depth, m.
    pub still_depth: f64,
}

impl SceneFacts {
    /// The source of the scene's parameter `field` (a key inside the stage, e.g. `tank`).
    pub fn source(&self, field: &str) -> Source {
        Source {
            node: self.node.clone(),
            key: format!("stages.{}.{field}", self.stage),
        }
    }

    /// The frame times' description used in messages: `49 frames over 1.2 s`.
    pub fn frames_text(&self) -> String {
        format!("{} frames over {} s", self.frames, self.duration)
    }
}

/// The grid a `grid` node samples its density on (eq. 3), passed on by `features` and `sdf`.
#[derive(Debug, Clone, PartialEq)]
pub struct GridFacts {
    /// The `grid` node.
    pub node: String,
    /// Its stage name.
    pub stage: String,
    /// The grid (covering the tank from x = 0).
    pub grid: Grid2,
}

impl GridFacts {
    /// The source of the grid's `cell`.
    pub fn source(&self) -> Source {
        Source {
            node: self.node.clone(),
            key: format!("stages.{}.cell", self.stage),
        }
    }

    /// The x range the grid spans, `[x(0), x(nx − 1)]`.
    pub fn x_span(&self) -> (f64, f64) {
        let g = &self.grid;
        (g.x(0), g.x(g.nx.saturating_sub(1)))
    }
}

/// What a `mesh` node makes: how many frames it meshes and how many preview meshes it keeps.
#[derive(Debug, Clone, PartialEq)]
pub struct MeshFacts {
    /// The `mesh` node.
    pub node: String,
    /// Its stage name.
    pub stage: String,
    /// Meshed frames (its `frames` selection over the members' frames).
    pub meshed: usize,
    /// Its `preview` parameter.
    pub preview: usize,
    /// Preview meshes kept: `preview` spread over the meshed frames (at most `meshed`).
    pub kept: usize,
}

/// Everything plan time knows of a node's output. Every field is optional: `None` is "not
/// known", and checks that need it are skipped.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Facts {
    /// The simulated scene the output's frames come from.
    pub scene: Option<SceneFacts>,
    /// The database grid the output is sampled on.
    pub grid: Option<GridFacts>,
    /// Members of a database (`features`, and each tile of `dissimilarity`).
    pub members: Option<usize>,
    /// The cut into blocks and the tile (`dissimilarity`).
    pub tile: Option<(usize, usize)>,
    /// What a `mesh` node keeps.
    pub meshes: Option<MeshFacts>,
    /// The memory the node itself needs while it computes (the engine takes it out of the
    /// node's facts, so it never passes downstream).
    pub memory: Option<MemoryNeed>,
}

/// What a node must hold in memory at once while it computes, as a kind derives it at plan
/// time: a lower bound, with what to say when it does not fit (see [`fits_memory`]).
#[derive(Debug, Clone, PartialEq)]
pub struct MemoryNeed {
    /// Bytes, at least.
    pub bytes: f64,
    /// The key inside the stage to change.
    pub path: String,
    /// Of what, for the message (`the density of 601 × 301 samples ...`).
    pub what: String,
    /// What to change.
    pub advice: String,
    /// The upstream values it depends on.
    pub upstream: Vec<Source>,
}

/// A parameter that contradicts an upstream node's parameters.
#[derive(Debug, Clone, PartialEq)]
pub struct Conflict {
    /// The offending key inside the stage (e.g. `section`); empty for the stage itself.
    pub path: String,
    /// Lower-case message naming the upstream value it conflicts with and what to do.
    pub message: String,
    /// The upstream parameters in conflict, located in the pipeline by the engine.
    pub upstream: Vec<Source>,
}

impl Conflict {
    /// A conflict of key `path` with the upstream values at `upstream`.
    pub fn new(path: impl Into<String>, message: impl Into<String>, upstream: Vec<Source>) -> Self {
        Conflict {
            path: path.into(),
            message: message.into(),
            upstream,
        }
    }
}

/// The memory a node may use when it runs: this machine's, or what its cluster job asks for.
#[derive(Debug, Clone, PartialEq)]
pub struct MemoryLimit {
    /// Bytes.
    pub bytes: f64,
    /// `None` for this machine's memory; for a cluster job, the node and the full key of its
    /// memory request (`stages.<stage>.resources.memory`), and the request as Slurm reads it
    /// (`2G`).
    pub request: Option<(Source, String)>,
}

impl MemoryLimit {
    /// The memory of the machine the command runs on, `bytes` as the command layer read it.
    pub fn machine(bytes: f64) -> MemoryLimit {
        MemoryLimit {
            bytes,
            request: None,
        }
    }
}

/// Refuses a node that must hold at least `need` bytes at once (`what` says of what) where it
/// may use only `limit`: it could not finish (the kernel or the cluster would end it while it
/// runs, after the nodes before it may have taken hours). `advice` says what to change. The
/// estimate is a lower bound, so nothing that could fit is refused; no limit refuses nothing.
pub fn fits_memory(need: &MemoryNeed, limit: Option<&MemoryLimit>) -> Result<(), Conflict> {
    let MemoryNeed {
        bytes: need,
        path,
        what,
        advice,
        upstream,
    } = need;
    let mut upstream = upstream.clone();
    let Some(limit) = limit.filter(|l| *need > l.bytes) else {
        return Ok(());
    };
    let (gb, have) = (need / 1e9, limit.bytes / 1e9);
    let message = match &limit.request {
        None => format!(
            "{what} would hold at least {gb:.1} GB in memory at once, more than this machine has \
             ({have:.1} GB): {advice}"
        ),
        Some((r, asked)) => {
            // In the request's units (Slurm counts G and M in 1024s), rounded up so that the
            // need never reads as equal to the request.
            let message = format!(
                "{what} would hold at least {:.2}G in memory at once (GiB, as Slurm counts; \
                 {gb:.1} GB), more than its job asks for ({asked}): {advice}, or ask for more \
                 with `{}`",
                (need / GIB * 100.0).ceil() / 100.0,
                r.key
            );
            upstream.push(r.clone());
            message
        }
    };
    Err(Conflict::new(path, message, upstream))
}

/// Bytes in a GiB, Slurm's `G`.
const GIB: f64 = 1024.0 * 1024.0 * 1024.0;

/// What a kind sees of the node it derives facts for.
pub struct PlanCtx<'a> {
    /// The node.
    pub node: &'a NodeMeta,
    /// The upstream nodes per port.
    pub inputs: Vec<Vec<&'a NodeMeta>>,
}

/// Whether the inputs of a gathering (or take-all) port agree on a fact: `get` picks it,
/// `same` compares two. `Ok` with the index of the first input that knows it (`None` when none
/// does) when every known one equals it; otherwise `Err` with the indices of that input and of
/// the first one unlike it, for the caller's message.
pub fn agreed<'f, T: ?Sized + 'f>(
    inputs: &[&'f Facts],
    get: impl Fn(&'f Facts) -> Option<&'f T>,
    same: impl Fn(&T, &T) -> bool,
) -> Result<Option<usize>, (usize, usize)> {
    let mut first: Option<(usize, &T)> = None;
    for (i, f) in inputs.iter().enumerate() {
        if let Some(v) = get(f) {
            match first {
                None => first = Some((i, v)),
                Some((k, a)) if !same(a, v) => return Err((k, i)),
                Some(_) => {}
            }
        }
    }
    Ok(first.map(|(k, _)| k))
}

#[cfg(test)]
mod checks_tests;

#[cfg(test)]
mod tests {
    use super::*;

    fn with_members(n: &[Option<usize>]) -> Vec<Facts> {
        n.iter()
            .map(|&m| Facts {
                members: m,
                ..Facts::default()
            })
            .collect()
    }

    #[test]
    fn agreed_finds_the_first_disagreement_and_skips_unknowns() {
        let f = with_members(&[None, Some(3), None, Some(3), Some(4), Some(5)]);
        let refs: Vec<&Facts> = f.iter().collect();
        let r = agreed(&refs, |f| f.members.as_ref(), |a, b| a == b);
        assert_eq!(r, Err((1, 4)));
        let r = agreed(&refs[..4], |f| f.members.as_ref(), |a, b| a == b);
        assert_eq!(r, Ok(Some(1)));
        let r = agreed(&refs[..1], |f| f.members.as_ref(), |a, b| a == b);
        assert_eq!(r, Ok(None));
    }

    #[test]
    fn a_node_is_refused_only_when_it_cannot_fit_in_memory() {
        let up = vec![Source {
            node: "wave".into(),
            key: "stages.wave.frames".into(),
        }];
        let machine = |bytes: f64| MemoryLimit {
            bytes,
            request: None,
        };
        let fits = |bytes: f64, limit: Option<&MemoryLimit>| {
            let need = MemoryNeed {
                bytes,
                path: "cell".into(),
                what: "the grid".into(),
                advice: "use a larger cell".into(),
                upstream: up.clone(),
            };
            fits_memory(&need, limit)
        };
        assert_eq!(fits(8e9, Some(&machine(16e9))), Ok(()));
        assert_eq!(fits(16e9, Some(&machine(16e9))), Ok(()));
        // Unknown memory refuses nothing.
        assert_eq!(fits(1e15, None), Ok(()));
        let c = fits(20e9, Some(&machine(16e9))).unwrap_err();
        assert_eq!(c.path, "cell");
        assert_eq!(c.upstream, up);
        assert_eq!(
            c.message,
            "the grid would hold at least 20.0 GB in memory at once, more than this machine \
             has (16.0 GB): use a larger cell"
        );
        // A cluster job's request: the message says so and points at the request too.
        let request = Source {
            node: "grid".into(),
            key: "stages.grid.resources.memory".into(),
        };
        let job = MemoryLimit {
            bytes: 2.0 * GIB,
            request: Some((request.clone(), "2G".into())),
        };
        let c = fits(3e9, Some(&job)).unwrap_err();
        assert_eq!(
            c.message,
            "the grid would hold at least 2.80G in memory at once (GiB, as Slurm counts; 3.0 \
             GB), more than its job asks for (2G): use a larger cell, or ask for more with \
             `stages.grid.resources.memory`"
        );
        // Just over the request: rounded up, never shown equal to it.
        let c = fits(2.0 * GIB + 1e6, Some(&job)).unwrap_err();
        assert!(c.message.contains("at least 2.01G"), "{}", c.message);
        assert_eq!(c.upstream, [up[0].clone(), request]);
    }
}
