//! The editing kernel: from a target shape drawn on a cross-section to one database member per
//! slice (docs/method.md §4, eqs. 6–8), optionally time-aligned (beyond the paper, §7), with
//! metrics that say how well the result realises the target (§6).
//!
//! The `select` stage's parameter table ([`SelectParams`]), for example:
//!
//! ```toml
//! section = 1.5                 # x of the cross-section plane, m
//! width = 1.0                   # lateral extent of the scene, m
//! slices = 10
//! target = { preset = "ramp", from = 0.25, to = 0.45 }
//! alpha = 0.7
//! fixed_slice = 1
//! method = "greedy"             # or "optimal"
//! align = "none"                # or "arrival"
//! arrival_fraction = 0.5
//! ```
//!
//! [`select`] is pure: the engine hands it the features of the database ([`Inputs`]) and stores
//! the [`Selection`]. Submodules: `target` (the drawn curve), `chain` (eqs. 6–8 and the exact
//! optimum), `timing` (alignment and metrics).
//!
//! ```
//! use wavedb::selection::{select, Inputs, SelectParams};
//! let params: SelectParams = toml::from_str(
//!     "section = 0.0\nslices = 2\nfixed_slice = 0\ntarget = { preset = \"flat\", height = 0.3 }",
//! ).unwrap();
//! // Two members, one frame, one column.
//! let inputs = Inputs {
//!     section_heights: &[0.1, 0.3],
//!     dissimilarity: &[0.0, 1.0, 1.0, 0.0],
//!     times: &[0.0],
//!     section_series: &[vec![0.1], vec![0.3]],
//!     heights: &[0.1, 0.3],
//!     nx: 1,
//! };
//! let sel = select(&params, &inputs).unwrap();
//! assert_eq!(sel.slices.iter().map(|s| s.member).collect::<Vec<_>>(), [1, 1]);
//! ```

mod chain;
mod target;
mod timing;

use serde::{Deserialize, Serialize};

use crate::params::{Invalid, check_positive, check_range};

pub use chain::{greedy, neighbour_terms, objective, optimal, pair_terms, shape_terms};
pub use target::{MAX_POINTS, Target, TargetSyntaxError};
pub use timing::{Metrics, arrival, arrival_shifts, member_arrival_shifts, member_time, metrics};

/// Most slices a selection may have; guards memory (N × L terms) against a typo.
pub const MAX_SLICES: usize = 10_000;

/// Parameters of the `select` stage (its TOML table). `section` and `target` are required;
/// every other field has the default stated.
#[derive(Serialize, Deserialize, Clone, Debug, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct SelectParams {
    /// s: position of the cross-section plane along x (world metres, the grid's frame); the
    /// plane is perpendicular to the travel direction. Required. The engine checks that it lies
    /// inside the grid.
    pub section: f64,
    /// Lateral extent of the 3D scene along z, metres, > 0. Default 1.0.
    #[serde(default = "default_width")]
    pub width: f64,
    /// L: number of slices, 1..=10000 ([`MAX_SLICES`]). Slices are evenly spaced across the
    /// width including both edges: `z_i = i · width / (L - 1)`; with L = 1 the one slice sits
    /// at `z = width / 2`. Default 10 (the paper's experiment).
    #[serde(default = "default_slices")]
    pub slices: usize,
    /// The target shape T(z) along the cross-section, sampled at the slice positions to give
    /// T(i) of eq. 6. Required. See [`Target`] for the forms.
    pub target: Target,
    /// α of eqs. 7–8, in [0, 1]: 1 follows the target only, 0 only keeps neighbours alike.
    /// Default 0.7 (the paper's preferred value).
    #[serde(default = "default_alpha")]
    pub alpha: f64,
    /// k: the slice (0-based) the greedy rule starts from (eq. 8), and the slice whose member
    /// sets the clock under `align = "arrival"`. Must be < `slices`. Default 1 (the paper's
    /// "second from the left"); set 0 when `slices = 1`.
    #[serde(default = "default_fixed_slice")]
    pub fixed_slice: usize,
    /// How to choose members: `"greedy"` (the paper's eq. 8) or `"optimal"` (the exact maximum
    /// of eq. 7). Default `"greedy"`.
    #[serde(default)]
    pub method: Method,
    /// Time alignment: `"none"` (every slice plays its member from its start, as in the paper)
    /// or `"arrival"` (shift each slice so the wave reaches the cross-section at the same
    /// instant in every slice). Default `"none"`.
    #[serde(default)]
    pub align: Align,
    /// For `align = "arrival"`: the wave arrives at s when h(s, t) first rises to this fraction
    /// of the way from its first-frame value to its peak (see [`arrival`]); 1 means the time of
    /// the peak. In (0, 1]. Default 0.5. Ignored with `align = "none"`.
    #[serde(default = "default_arrival_fraction")]
    pub arrival_fraction: f64,
}

fn default_width() -> f64 {
    1.0
}
fn default_slices() -> usize {
    10
}
fn default_alpha() -> f64 {
    0.7
}
fn default_fixed_slice() -> usize {
    1
}
fn default_arrival_fraction() -> f64 {
    0.5
}

/// How members are chosen for the slices.
#[derive(Serialize, Deserialize, Clone, Copy, Debug, PartialEq, Eq, Default)]
#[serde(rename_all = "lowercase")]
pub enum Method {
    /// The paper's greedy rule, eq. 8, filling outward from the fixed slice; O(L · N).
    #[default]
    Greedy,
    /// The exact maximum of eq. 7 by dynamic programming over the chain; O(L · N²).
    Optimal,
}

/// Time alignment of the slices.
#[derive(Serialize, Deserialize, Clone, Copy, Debug, PartialEq, Eq, Default)]
#[serde(rename_all = "lowercase")]
pub enum Align {
    /// No shift: every slice plays its member from its first frame.
    #[default]
    None,
    /// Shift each slice so its wave arrives at the cross-section when the fixed slice's does.
    Arrival,
}

impl SelectParams {
    /// Parameters with every default and the two required values.
    pub fn new(section: f64, target: Target) -> Self {
        SelectParams {
            section,
            width: default_width(),
            slices: default_slices(),
            target,
            alpha: default_alpha(),
            fixed_slice: default_fixed_slice(),
            method: Method::default(),
            align: Align::default(),
            arrival_fraction: default_arrival_fraction(),
        }
    }

    /// Checks ranges and consistency; paths are keys of the stage table.
    pub fn validate(&self) -> Result<(), Invalid> {
        if !self.section.is_finite() {
            return Err(Invalid::new(
                "section",
                format!(
                    "must be a finite x position in metres, got {}",
                    self.section
                ),
            ));
        }
        check_positive("width", self.width)?;
        if self.slices == 0 || self.slices > MAX_SLICES {
            return Err(Invalid::new(
                "slices",
                format!("must be between 1 and {MAX_SLICES}, got {}", self.slices),
            ));
        }
        self.target.validate("target")?;
        check_range("alpha", self.alpha, 0.0, 1.0)?;
        if self.fixed_slice >= self.slices {
            return Err(Invalid::new(
                "fixed_slice",
                format!(
                    "must be less than slices ({}), got {}: slices are numbered from 0",
                    self.slices, self.fixed_slice
                ),
            ));
        }
        check_range("arrival_fraction", self.arrival_fraction, 0.0, 1.0)?;
        if self.arrival_fraction <= 0.0 {
            return Err(Invalid::new(
                "arrival_fraction",
                "must be > 0 (0 would place the arrival at the first frame): use a value in (0, 1]",
            ));
        }
        let targets = self.targets();
        let first =
            |bad: fn(f64) -> bool| targets.iter().copied().enumerate().find(|&(_, t)| bad(t));
        if let Some((i, t)) = first(|t| !t.is_finite()) {
            return Err(Invalid::new(
                "target",
                format!("gives a non-finite height {t} at slice {i}: use finite heights"),
            ));
        }
        if let Some((i, t)) = first(|t| t.abs() > MAX_TARGET_HEIGHT) {
            return Err(Invalid::new(
                "target",
                format!(
                    "gives the height {t:e} m at slice {i}: heights are in metres, within \
                     ±{MAX_TARGET_HEIGHT} m"
                ),
            ));
        }
        Ok(())
    }

    /// z of every slice, metres: `i · width / (L - 1)`, or `width / 2` for L = 1.
    pub fn slice_positions(&self) -> Vec<f64> {
        let l = self.slices;
        if l == 1 {
            return vec![self.width / 2.0];
        }
        (0..l)
            .map(|i| i as f64 * self.width / (l - 1) as f64)
            .collect()
    }

    /// T(i) of eq. 6: the target sampled at [`SelectParams::slice_positions`].
    pub fn targets(&self) -> Vec<f64> {
        self.slice_positions()
            .into_iter()
            .map(|z| self.target.height_at(z, self.width))
            .collect()
    }
}

/// The largest target height, metres, either sign. Far above any tank, and far enough
/// below overflow that squared errors (eq. 6) stay finite.
pub const MAX_TARGET_HEIGHT: f64 = 1000.0;

/// The database features `select` works on (all from one database, one grid).
#[derive(Clone, Copy, Debug)]
pub struct Inputs<'a> {
    /// H_n(s) of eq. 4 at the cross-section, one per member (N ≥ 1), metres.
    pub section_heights: &'a [f64],
    /// D of eq. 5, N × N row-major: `dissimilarity[n * N + m]` = D_nm ("m seen from n"),
    /// row-normalised, not symmetric.
    pub dissimilarity: &'a [f64],
    /// Frame times, seconds, T ≥ 1, strictly increasing; shared by all members.
    pub times: &'a [f64],
    /// h_n(s, t): N series of T heights at the cross-section, metres.
    pub section_series: &'a [Vec<f64>],
    /// h_n(a, t) for every column a: N × T × nx, `heights[(n * T + f) * nx + a]`, metres.
    pub heights: &'a [f32],
    /// Columns of the grid (nx ≥ 1).
    pub nx: usize,
}

/// Why `select` cannot run.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum SelectError {
    /// A parameter is out of range.
    #[error("invalid select parameter {0}")]
    Params(Invalid),
    /// The database is empty.
    #[error("the database has no members: build it with at least one simulation")]
    NoMembers,
    /// There are no frames.
    #[error("the database has no frames: members need at least one output frame")]
    NoFrames,
    /// The grid has no columns.
    #[error("the height fields have no columns (nx = 0): grid the database with nx ≥ 1")]
    NoColumns,
    /// An input array has the wrong length.
    #[error(
        "{what} has {got} values but {expected} were expected ({shape}): the inputs must come from one database"
    )]
    Length {
        /// Which input.
        what: String,
        /// Its length.
        got: usize,
        /// The length implied by N, T and nx.
        expected: usize,
        /// The expected shape, in words.
        shape: &'static str,
    },
    /// An input value is NaN or infinite.
    #[error("{what}[{index}] is {value}: inputs must be finite, rebuild the features")]
    NonFinite {
        /// Which input.
        what: String,
        /// Flat index of the value.
        index: usize,
        /// The value.
        value: f64,
    },
    /// Frame times do not increase strictly.
    #[error(
        "frame times must increase strictly, but times[{index}] = {value} follows {previous}: check the database's frame times"
    )]
    TimesNotIncreasing {
        /// Index of the offending time.
        index: usize,
        /// Its value.
        value: f64,
        /// The value before it.
        previous: f64,
    },
}

impl From<Invalid> for SelectError {
    fn from(e: Invalid) -> Self {
        SelectError::Params(e)
    }
}

/// One slice of the result.
#[derive(Serialize, Deserialize, Clone, Debug, PartialEq)]
pub struct SliceChoice {
    /// Lateral position z_i, metres.
    pub z: f64,
    /// T(i), metres.
    pub target: f64,
    /// d(i): the chosen member, 0-based in input order.
    pub member: usize,
    /// H_{d(i)}(s), metres.
    pub height: f64,
    /// S_h(d(i), i) of eq. 6.
    pub shape_term: f64,
    /// S_d(d(i), i) of eq. 7, unweighted: Σ over existing neighbours j of (1 - D²_{d(i),d(j)}).
    /// So `objective = Σ_i α shape_term + (1 - α) neighbour_term`.
    pub neighbour_term: f64,
    /// Seconds: the slice shows its member at output time `t + shift` (0 with `align = "none"`).
    pub shift: f64,
}

/// The result of the `select` stage.
#[derive(Serialize, Deserialize, Clone, Debug, PartialEq)]
pub struct Selection {
    /// Per slice, left (z = 0) to right.
    pub slices: Vec<SliceChoice>,
    /// H_n(s) of every member (copied from the inputs for plots).
    pub section_heights: Vec<f64>,
    /// The members by index as [`SliceChoice::member`] counts them, named by their sweep
    /// values as their node ids show them (`column_height=0.3`); empty when the caller gave
    /// none.
    #[serde(default)]
    pub member_ids: Vec<String>,
    /// S of eq. 7 for the chosen assignment, whichever method chose it.
    pub objective: f64,
    /// α used.
    pub alpha: f64,
    /// Method used.
    pub method: Method,
    /// Alignment used.
    pub align: Align,
    /// Fixed slice k used.
    pub fixed_slice: usize,
    /// With `align = "arrival"`, every member's shift in seconds on the slices' clock
    /// ([`member_arrival_shifts`]; a slice's own `shift` is its member's): what a member
    /// passed through between two slices plays at (`mesh.through`). Empty with `"none"`.
    #[serde(default)]
    pub member_shifts: Vec<f64>,
    /// Quality of the result.
    pub metrics: Metrics,
}

/// Runs the `select` stage: validates, chooses a member per slice (greedy eq. 8 or exact
/// eq. 7), computes shifts (`align`) and metrics.
pub fn select(params: &SelectParams, inputs: &Inputs) -> Result<Selection, SelectError> {
    params.validate()?;
    let n = check_inputs(inputs)?;
    let z = params.slice_positions();
    let targets = params.targets();
    let l = targets.len();
    let shape = shape_terms(inputs.section_heights, &targets);
    let d = inputs.dissimilarity;
    let alpha = params.alpha;
    let assignment = match params.method {
        Method::Greedy => greedy(&shape, d, n, alpha, params.fixed_slice),
        Method::Optimal => optimal(&shape, d, n, alpha),
    };
    let neighbour = neighbour_terms(d, n, &assignment);
    // A slice plays at its member's shift (`arrival_shifts`).
    let member_shifts = match params.align {
        Align::None => Vec::new(),
        Align::Arrival => member_arrival_shifts(
            inputs.times,
            inputs.section_series,
            &assignment,
            params.fixed_slice,
            params.arrival_fraction,
        ),
    };
    let shifts: Vec<f64> = match params.align {
        Align::None => vec![0.0; l],
        Align::Arrival => assignment.iter().map(|&m| member_shifts[m]).collect(),
    };
    let metrics = metrics(inputs, &assignment, &targets, &shifts);
    let slices = (0..l)
        .map(|i| {
            let m = assignment[i];
            SliceChoice {
                z: z[i],
                target: targets[i],
                member: m,
                height: inputs.section_heights[m],
                shape_term: shape[m * l + i],
                neighbour_term: neighbour[i],
                shift: shifts[i],
            }
        })
        .collect();
    Ok(Selection {
        slices,
        section_heights: inputs.section_heights.to_vec(),
        member_ids: Vec::new(),
        objective: objective(&shape, d, n, alpha, &assignment),
        alpha,
        method: params.method,
        align: params.align,
        fixed_slice: params.fixed_slice,
        member_shifts,
        metrics,
    })
}

/// Checks the shapes and values of the inputs; returns N.
fn check_inputs(inputs: &Inputs) -> Result<usize, SelectError> {
    let n = inputs.section_heights.len();
    if n == 0 {
        return Err(SelectError::NoMembers);
    }
    let nt = inputs.times.len();
    if nt == 0 {
        return Err(SelectError::NoFrames);
    }
    if inputs.nx == 0 {
        return Err(SelectError::NoColumns);
    }
    let length = |what: &str, got: usize, expected: Option<usize>, shape| match expected {
        Some(e) if e == got => Ok(()),
        e => Err(SelectError::Length {
            what: what.to_string(),
            got,
            expected: e.unwrap_or(usize::MAX),
            shape,
        }),
    };
    length(
        "dissimilarity",
        inputs.dissimilarity.len(),
        n.checked_mul(n),
        "members × members",
    )?;
    length(
        "section_series",
        inputs.section_series.len(),
        Some(n),
        "one series per member",
    )?;
    for (m, s) in inputs.section_series.iter().enumerate() {
        length(
            &format!("section_series[{m}]"),
            s.len(),
            Some(nt),
            "one value per frame",
        )?;
    }
    length(
        "heights",
        inputs.heights.len(),
        n.checked_mul(nt).and_then(|x| x.checked_mul(inputs.nx)),
        "members × frames × columns",
    )?;
    check_finite("section_heights", inputs.section_heights)?;
    check_finite("dissimilarity", inputs.dissimilarity)?;
    check_finite("times", inputs.times)?;
    for (m, s) in inputs.section_series.iter().enumerate() {
        check_finite(&format!("section_series[{m}]"), s)?;
    }
    check_finite("heights", inputs.heights)?;
    if let Some(index) = (1..nt).find(|&f| inputs.times[f] <= inputs.times[f - 1]) {
        return Err(SelectError::TimesNotIncreasing {
            index,
            value: inputs.times[index],
            previous: inputs.times[index - 1],
        });
    }
    Ok(n)
}

/// Values whose finiteness [`check_finite`] can test.
trait Finite: Copy + Into<f64> {
    fn finite(self) -> bool;
}
impl Finite for f64 {
    fn finite(self) -> bool {
        self.is_finite()
    }
}
impl Finite for f32 {
    fn finite(self) -> bool {
        self.is_finite()
    }
}

/// Fails with the first non-finite value of `values`. The first pass is a branch-free fold the
/// compiler vectorises (clean inputs are the rule and the height fields are large); only a
/// failure pays for locating the value.
fn check_finite<T: Finite>(what: &str, values: &[T]) -> Result<(), SelectError> {
    if values.iter().fold(true, |ok, &v| ok & v.finite()) {
        return Ok(());
    }
    let index = values.iter().position(|&v| !v.finite()).unwrap_or(0);
    Err(SelectError::NonFinite {
        what: what.to_string(),
        index,
        value: values.get(index).map_or(f64::NAN, |&v| v.into()),
    })
}

/// The selection as JSON for reports and plots: `slices: [{z, target, member, height,
/// shape_term, neighbour_term, shift}]`, `section_heights`, `objective`, `alpha`, `method`,
/// `fixed_slice`, `align`, `member_shifts`, `metrics: {peak_error, simultaneous_error,
/// simultaneous_time, seam}`.
pub fn to_json(sel: &Selection) -> serde_json::Value {
    use serde_json::json;
    let slices: Vec<serde_json::Value> = sel
        .slices
        .iter()
        .map(|s| {
            json!({
                "z": s.z,
                "target": s.target,
                "member": s.member,
                "height": s.height,
                "shape_term": s.shape_term,
                "neighbour_term": s.neighbour_term,
                "shift": s.shift,
            })
        })
        .collect();
    let name = |m: Method| match m {
        Method::Greedy => "greedy",
        Method::Optimal => "optimal",
    };
    let align = match sel.align {
        Align::None => "none",
        Align::Arrival => "arrival",
    };
    json!({
        "slices": slices,
        "member_ids": sel.member_ids,
        "section_heights": sel.section_heights,
        "objective": sel.objective,
        "alpha": sel.alpha,
        "method": name(sel.method),
        "fixed_slice": sel.fixed_slice,
        "align": align,
        "member_shifts": sel.member_shifts,
        "metrics": {
            "peak_error": sel.metrics.peak_error,
            "simultaneous_error": sel.metrics.simultaneous_error,
            "simultaneous_time": sel.metrics.simultaneous_time,
            "seam": sel.metrics.seam,
            "seam_field": sel.metrics.seam_field,
        },
    })
}

/// One CSV row per slice with header
/// `slice,z,target,member,member_id,height,shape_term,neighbour_term,shift`; numbers in Rust's
/// shortest round-trip form, the member's id quoted (empty when unknown).
pub fn slices_csv(sel: &Selection) -> String {
    let mut out =
        String::from("slice,z,target,member,member_id,height,shape_term,neighbour_term,shift\n");
    for (i, s) in sel.slices.iter().enumerate() {
        let id = sel.member_ids.get(s.member).map_or("", String::as_str);
        out.push_str(&format!(
            "{i},{},{},{},\"{}\",{},{},{},{}\n",
            s.z,
            s.target,
            s.member,
            id.replace('"', "\"\""),
            s.height,
            s.shape_term,
            s.neighbour_term,
            s.shift
        ));
    }
    out
}

#[cfg(test)]
mod tests;
