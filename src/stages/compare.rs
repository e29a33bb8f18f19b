//! `compare`: the speed-versus-accuracy study's errors of resolution variants against the
//! finest variant and the experiment, via [`crate::study`].

use std::path::PathBuf;
use std::sync::Arc;

use serde::{Deserialize, Serialize};

use super::facts::{Conflict, PlanCtx, SceneFacts, Source, agreed};
use super::{
    Artifact, Ctx, Exporter, Facts, Kind, Output, Params, Port, PortMode, StageError, typed,
};
use crate::field::Fields;
use crate::node::NodeMeta;
use crate::params::{Invalid, check_range};
use crate::study::compare::{self, Experiment, FrontSettings};
use crate::study::{CompareError, Comparison, Row, plots, table};

/// What a `compare` stage measures; each takes one kind of input stage.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Metric {
    /// The surge front of `simulate` stages (and the experiment, for a dam break).
    Front,
    /// The maximum heights `H_n(a)` (eq. 4) of `features` stages.
    Heights,
    /// The signed distance field at a cross-section, of `sdf` stages.
    Section,
    /// The quality of the edits of `select` stages: each against its own target, so no
    /// variant is a reference (a study of database sizes and slice counts).
    Edit,
    /// The noise floor of an ensemble of `features` stages (one database per perturbation
    /// of the same scenes): neighbouring members' difference against the ensemble's spread.
    Noise,
    /// The members of an `sdf` stage in threes: the outer two blended half way against the
    /// middle one, the ground truth of the interpolation between slices.
    Interpolation,
}

impl Metric {
    fn input_kind(self) -> &'static str {
        match self {
            Metric::Front => "simulate",
            Metric::Heights => "features",
            Metric::Section => "sdf",
            Metric::Edit => "select",
            Metric::Noise => "features",
            Metric::Interpolation => "sdf",
        }
    }
    fn name(self) -> &'static str {
        match self {
            Metric::Front => "front",
            Metric::Heights => "heights",
            Metric::Section => "section",
            Metric::Edit => "edit",
            Metric::Noise => "noise",
            Metric::Interpolation => "interpolation",
        }
    }
}

/// Parameters of `compare`. TOML schema.
#[derive(Serialize, Deserialize, Clone, Debug, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct CompareParams {
    /// What is compared (required): `"front"` (input: a `simulate` stage), `"heights"`
    /// (a `features` stage), `"section"` (an `sdf` stage), `"edit"` (a `select` stage) or
    /// `"noise"` (a `features` stage swept over perturbations) or `"interpolation"` (the
    /// members of an `sdf` stage).
    pub metric: Metric,
    /// `front` only: height in metres a column's water must exceed to count as the front;
    /// 0 (default) is the dry-bed surge front, a level above the still water finds a bore.
    #[serde(default)]
    pub level: f64,
    /// `front` only: `"martin-moyce"` also compares with Martin & Moyce (1952) (a column
    /// twice as tall as wide on a dry bed) and Ritter's front speed; default `"none"`.
    #[serde(default)]
    pub experiment: Experiment,
    /// `front` with an experiment: last dimensionless time `T = t √(2g/a)` compared
    /// (default 3, the window of the validation); valid range (0, 10].
    #[serde(default = "default_t_max")]
    pub t_max: f64,
    /// `front` with an experiment: gravity the simulations ran with, m/s² (default 9.81).
    #[serde(default = "default_gravity")]
    pub gravity: f64,
    /// `section` and `noise` only (required there): the cross-section `x` in metres.
    #[serde(default)]
    pub section: Option<f64>,
}

fn default_t_max() -> f64 {
    3.0
}

fn default_gravity() -> f64 {
    9.81
}

impl CompareParams {
    /// Checks ranges and which keys go with which metric.
    pub fn validate(&self) -> Result<(), Invalid> {
        check_range("level", self.level, 0.0, 1000.0)?;
        check_range("t_max", self.t_max, 1e-6, 10.0)?;
        check_range("gravity", self.gravity, 1e-6, 1000.0)?;
        let first = crate::study::reference::MARTIN_MOYCE_N2[0].0;
        if self.experiment == Experiment::MartinMoyce && self.t_max < first {
            return Err(Invalid::new(
                "t_max",
                format!(
                    "is {}, before the first measured point of Martin & Moyce (T = {first}): \
                     nothing would be compared; set t_max ≥ {first} (default 3)",
                    self.t_max
                ),
            ));
        }
        let front = self.metric == Metric::Front;
        if !front && self.level != 0.0 {
            return Err(Invalid::new(
                "level",
                "applies to metric = \"front\" only: remove it",
            ));
        }
        if !front && self.experiment != Experiment::None {
            return Err(Invalid::new(
                "experiment",
                "applies to metric = \"front\" only: remove it",
            ));
        }
        match (self.metric, self.section) {
            (Metric::Section | Metric::Noise, None) => Err(Invalid::new(
                "section",
                format!(
                    "metric = \"{}\" needs the cross-section: set section = x in metres",
                    self.metric.name()
                ),
            )),
            (Metric::Section | Metric::Noise, Some(s)) => check_range("section", s, -1e6, 1e6),
            (_, Some(_)) => Err(Invalid::new(
                "section",
                "applies to metric = \"section\" or \"noise\" only: remove it",
            )),
            (_, None) => Ok(()),
        }
    }
}

/// The front counts columns whose water rises above `level`; water never stands above the
/// tank's walls (particles leaving over the rim are removed), so a level at or above them
/// would find no front in any frame and report a meaningless zero error.
fn level_fits(p: &CompareParams, s: &SceneFacts) -> Result<(), Conflict> {
    if p.level < s.tank[1] {
        return Ok(());
    }
    Err(Conflict::new(
        "level",
        format!(
            "level = {} m is not below the {} m walls of the tank of `{}`, so no water would \
             reach it and no front would be found: set level below the water's height (0 for \
             the dry-bed surge front)",
            p.level, s.tank[1], s.node
        ),
        vec![s.source("tank")],
    ))
}

/// A length for a message: sums of lattice spacings printed to the nanometre, so that
/// 0.30000000000000004 reads 0.3.
fn tidy(x: f64) -> f64 {
    (x * 1e9).round() / 1e9
}

/// The plan-time part of the Martin & Moyce comparison for one simulated scene, on the
/// column as released on the lattice (what the run measures from its particles,
/// `study::compare`, which checks again when the node runs).
fn martin_moyce_fits(p: &CompareParams, s: &SceneFacts) -> Result<(), Conflict> {
    let [a, h] = s.column;
    if (s.gravity - p.gravity).abs() > 1e-9 * p.gravity.max(1.0) {
        return Err(Conflict::new(
            "gravity",
            format!(
                "gravity = {} but `{}` ran with gravity = {}: the dimensionless time \
                 T = t √(2g/a) needs the simulations' gravity: set gravity = {} here",
                p.gravity, s.node, s.gravity, s.gravity
            ),
            vec![s.source("gravity")],
        ));
    }
    if s.still_depth > p.level {
        return Err(Conflict::new(
            "experiment",
            format!(
                "experiment = \"martin-moyce\" is a dam break on a dry bed, but `{}` has \
                 still water {} m deep, above level = {} m (the front would be the far wall): \
                 set still_water.depth = 0 in the simulation, or compare without the experiment",
                s.node, s.still_depth, p.level
            ),
            vec![s.source("still_water.depth")],
        ));
    }
    if a <= 0.0 || (h / a - 2.0).abs() > 0.1 {
        return Err(Conflict::new(
            "experiment",
            format!(
                "experiment = \"martin-moyce\" needs a column twice as tall as wide (n² = 2), \
                 but the column of `{}` is {} m wide and {} m tall on its lattice (the sites \
                 inside the declared column, l0 = {}): set column.height = {} there, or \
                 compare without the experiment",
                s.node,
                tidy(a),
                tidy(h),
                s.l0,
                tidy(2.0 * a)
            ),
            vec![s.source("column")],
        ));
    }
    let t_end = s.duration * (2.0 * p.gravity / a).sqrt();
    if p.t_max > t_end * (1.0 + 1e-9) {
        return Err(Conflict::new(
            "t_max",
            format!(
                "t_max = {} goes past the end of `{}`, whose duration = {} s is T = {t_end:.3} \
                 (T = t √(2g/a), a = {} m): set t_max ≤ {:.3}, or duration ≥ {:.4} s there",
                p.t_max,
                s.node,
                s.duration,
                tidy(a),
                (t_end * 1e3).floor() / 1e3,
                (p.t_max / (2.0 * p.gravity / a).sqrt() * 1e4).ceil() / 1e4
            ),
            vec![s.source("duration")],
        ));
    }
    Ok(())
}

/// The variants must be told apart by numbers, with a finest one among them when `finest`
/// (a resolution sweep): the rule [`table::parameters`] and [`table::finest`] apply when the
/// node runs, checked on the variants' sweep coordinates, which the plan knows. A refusal
/// points at the sweeps of the parameters it names, where they are declared upstream.
fn resolution_sweep(variants: &[&NodeMeta], finest: bool) -> Result<(), Conflict> {
    if variants.is_empty() {
        return Ok(());
    }
    let coords: Vec<Vec<(String, String)>> = variants.iter().map(|m| m.coords.clone()).collect();
    let refuse = |e: CompareError, labels: &[String]| {
        Conflict::new(
            "inputs",
            format!("cannot compare the nodes of `{}`: {e}", variants[0].stage),
            sweep_sources(variants, labels),
        )
    };
    let (parameters, values) = table::parameters(&coords).map_err(|e| {
        let labels = match &e {
            CompareError::NotNumeric(label, _) => vec![label.clone()],
            _ => vec![],
        };
        refuse(e, &labels)
    })?;
    if finest {
        table::finest(&values)
            .ok_or_else(|| refuse(CompareError::NoFinest(parameters.join(", ")), &parameters))?;
    }
    Ok(())
}

/// The section lies on every variant's grid (`section` and `noise`).
fn section_fits(p: &CompareParams, variants: &[&Facts]) -> Result<(), Conflict> {
    let s = p.section.unwrap_or_default();
    for f in variants {
        let Some(g) = f.grid.as_ref() else { continue };
        let (a, b) = g.x_span();
        if s < a || s > b {
            let mut upstream = vec![g.source()];
            if let Some(sc) = &f.scene {
                upstream.insert(0, sc.source("tank"));
            }
            return Err(Conflict::new(
                "section",
                format!(
                    "section = {s} lies outside the grid of `{}`, which spans x in \
                     [{a}, {b}] m: choose a cross-section inside every variant's tank",
                    g.node
                ),
                upstream,
            ));
        }
    }
    Ok(())
}

/// An ensemble is two or more variants that differ in one swept value only (the
/// perturbation's seed): a second difference would be counted as chaos.
fn ensemble_fits(variants: &[&NodeMeta]) -> Result<(), Conflict> {
    let Some(first) = variants.first() else {
        return Ok(());
    };
    let coords: Vec<Vec<(String, String)>> = variants.iter().map(|m| m.coords.clone()).collect();
    let mut varying: Vec<String> = Vec::new();
    for c in &coords {
        for (l, v) in c {
            let differs = coords
                .iter()
                .any(|o| o.iter().find(|(k, _)| k == l).map(|(_, x)| x) != Some(v));
            if differs && !varying.contains(l) {
                varying.push(l.clone());
            }
        }
    }
    let refuse = |msg: String, labels: &[String]| {
        Conflict::new("inputs", msg, sweep_sources(variants, labels))
    };
    if variants.len() < 2 {
        return Err(refuse(
            format!(
                "metric = \"noise\" needs an ensemble, but `{}` has one variant: sweep the \
                 simulations' `perturb.seed` with role = \"variant\" (two seeds or more)",
                first.stage
            ),
            &[],
        ));
    }
    if varying.len() != 1 {
        return Err(refuse(
            format!(
                "metric = \"noise\" compares an ensemble of one scene, but the variants of `{}` \
                 differ in {}: sweep only the perturbation's seed as a variant",
                first.stage,
                varying.join(", ")
            ),
            &varying,
        ));
    }
    Ok(())
}

/// The declared sweep keys of the axes labelled `labels`, as the variants carry them.
fn sweep_sources(variants: &[&NodeMeta], labels: &[String]) -> Vec<Source> {
    let mut out = Vec::new();
    for label in labels {
        let site = variants.iter().find_map(|m| {
            let k = m.coords.iter().position(|(l, _)| l == label)?;
            m.sweeps.get(k)
        });
        if let Some(site) = site {
            out.extend(site.keys.iter().map(|key| Source {
                node: site.stage.clone(),
                key: key.clone(),
            }));
        }
    }
    out
}

/// The `compare` kind.
pub struct Compare;

impl Kind for Compare {
    fn name(&self) -> &'static str {
        "compare"
    }
    fn version(&self) -> u32 {
        // 3: a lowercase `l` and a digit `1` unlike each other and `I` in the plots' labels.
        // 4: a chart's legend takes the corner of the plot that covers the least data.
        // 5: when every corner covers data, the y range grows to make room above it.
        // 6: a log axis spanning less than a decade is labelled in linear steps.
        // 7: markers at the range's ends drawn whole; the nearer of two tick steps; the
        //    quantities and units named (render::DRAWING_VERSION 4).
        // The plots are drawn from the output, so later drawing changes redraw them through
        // `files_version` instead.
        // 8: the `edit`, `noise` and `interpolation` metrics.
        // 9: `interpolation` also measures the warped blend.
        // 10: the warp's flows rounded to 1/64 cell (`mesh::warp::VERSION` 2).
        // 11: spacings of `interpolation` and `noise` rows to 12 significant digits, so
        //     that equally spaced triples share one.
        // 12: `interpolation` also measures the field through the members in between.
        12
    }
    fn ports(&self) -> &'static [Port] {
        &[Port {
            name: "variants",
            kinds: &["simulate", "features", "sdf", "select"],
            mode: PortMode::All,
        }]
    }
    fn check(&self, params: &toml::Value) -> Result<Params, Invalid> {
        typed::<CompareParams>(params, |p| p.validate())
    }
    fn check_inputs(&self, params: &Params, input_kinds: &[&str]) -> Result<(), Invalid> {
        let p: &CompareParams = params.get().map_err(|e| Invalid::new("", e.to_string()))?;
        let want = p.metric.input_kind();
        match input_kinds.first() {
            Some(&k) if k == want => Ok(()),
            Some(&k) => Err(Invalid::new(
                "metric",
                format!(
                    "metric = \"{}\" compares `{want}` stages but the input is a `{k}` stage: set inputs to a `{want}` stage or choose the metric for `{k}`",
                    p.metric.name()
                ),
            )),
            None => Ok(()),
        }
    }
    /// Checks the parameters against every variant's scene and grid, by the rules the node
    /// applies when it runs: the variants differ in numbers with a finest variant among them
    /// (a resolution sweep), the variants' frames agree (`front`, `section`), their member
    /// counts agree (`heights`), the section lies on every grid (`section`), the `level` lies
    /// below the tank's walls (`front`); with the Martin & Moyce experiment, the simulations ran with this `gravity`, on a dry bed (below
    /// `level`), with a column twice as tall as wide, for at least `t_max`.
    fn facts(
        &self,
        ctx: &PlanCtx,
        params: &Params,
        inputs: &[Vec<&Facts>],
    ) -> Result<Facts, Conflict> {
        let Ok(p) = params.get::<CompareParams>() else {
            return Ok(Facts::default());
        };
        resolution_sweep(
            &ctx.inputs[0],
            !matches!(
                p.metric,
                Metric::Edit | Metric::Noise | Metric::Interpolation
            ),
        )?;
        let variants = &inputs[0];
        if !matches!(p.metric, Metric::Heights | Metric::Edit) {
            agreed(
                variants,
                |f| f.scene.as_ref(),
                |a, b| a.frames == b.frames && a.duration == b.duration,
            )
            .map_err(|(i, j)| {
                let scene = |k: usize| variants[k].scene.as_ref().expect("known");
                let (a, b) = (scene(i), scene(j));
                Conflict::new(
                    "inputs",
                    format!(
                        "the variants have different frame times: `{}` stores {}, `{}` {}; \
                         errors are taken frame by frame: give every variant the same duration \
                         and frames",
                        a.node,
                        a.frames_text(),
                        b.node,
                        b.frames_text()
                    ),
                    vec![a.source("duration"), b.source("duration")],
                )
            })?;
        }
        match p.metric {
            Metric::Front => {
                for s in variants.iter().filter_map(|f| f.scene.as_ref()) {
                    level_fits(p, s)?;
                    if p.experiment == Experiment::MartinMoyce {
                        martin_moyce_fits(p, s)?;
                    }
                }
            }
            Metric::Heights | Metric::Noise => {
                agreed(variants, |f| f.members.as_ref(), |a, b| a == b).map_err(|(i, j)| {
                    let count = |k: usize| variants[k].members.unwrap_or_default();
                    let (a, b) = (count(i), count(j));
                    Conflict::new(
                        "inputs",
                        format!(
                            "the variants' databases have different member counts ({a} and \
                             {b}): members are compared by position: sweep the same members in \
                             each variant"
                        ),
                        vec![],
                    )
                })?;
            }
            Metric::Section => section_fits(p, variants)?,
            // Each edit is judged against its own target; its inputs were checked by `select`.
            // An interpolation's members share frames (checked above) and a grid (`mesh`'s
            // rule, checked when the triples are formed).
            Metric::Edit | Metric::Interpolation => {}
        }
        if p.metric == Metric::Noise {
            ensemble_fits(&ctx.inputs[0])?;
            section_fits(p, variants)?;
        }
        Ok(Facts::default())
    }
    fn run(
        &self,
        ctx: &Ctx,
        params: &Params,
        inputs: &[Vec<Arc<Output>>],
    ) -> Result<Output, StageError> {
        let p: &CompareParams = params.get()?;
        let metas = &ctx.inputs[0];
        let coords: Vec<Vec<(String, String)>> = metas.iter().map(|m| m.coords.clone()).collect();
        if coords.is_empty() {
            return Err(StageError("`compare` got no variant".into()));
        }
        let (parameters, values) = table::parameters(&coords).map_err(err)?;
        // Edits are measured against their own targets: a variant stands as the table's
        // reference only by name, and no error is measured against it.
        let reference = match p.metric {
            Metric::Edit | Metric::Noise | Metric::Interpolation => {
                table::finest(&values).unwrap_or(0)
            }
            _ => table::finest(&values)
                .ok_or_else(|| err(CompareError::NoFinest(parameters.join(", "))))?,
        };
        let outs = &inputs[0];
        let (columns, errors, sizes) = match p.metric {
            Metric::Front => {
                let sims = outs
                    .iter()
                    .map(|o| o.simulation())
                    .collect::<Result<Vec<_>, _>>()?;
                let settings = FrontSettings {
                    level: p.level,
                    experiment: p.experiment,
                    t_max: p.t_max,
                    gravity: p.gravity,
                };
                let (c, e) = compare::fronts(&sims, reference, &settings).map_err(err)?;
                let sizes: Vec<u64> = sims
                    .iter()
                    .map(|s| {
                        (s.frames.first().map_or(0, |f| f.x.len()) + s.boundary.x.len()) as u64
                    })
                    .collect();
                (c, e, sizes)
            }
            Metric::Heights => {
                let dbs = outs
                    .iter()
                    .map(|o| o.database())
                    .collect::<Result<Vec<_>, _>>()?;
                let (c, e) = compare::heights(&dbs, reference).map_err(err)?;
                (c, e, dbs.iter().map(|d| d.grid.len() as u64).collect())
            }
            Metric::Section => {
                let fields = outs
                    .iter()
                    .map(|o| o.sdf())
                    .collect::<Result<Vec<_>, _>>()?;
                let s = p.section.unwrap_or_default();
                let (c, e) = compare::sections(&fields, reference, s).map_err(err)?;
                (c, e, fields.iter().map(|f| f.grid.len() as u64).collect())
            }
            Metric::Edit => {
                let sels = outs
                    .iter()
                    .map(|o| o.selection())
                    .collect::<Result<Vec<_>, _>>()?;
                let (c, e) = compare::edits(&sels);
                // The problem size of an edit is its database's size.
                (
                    c,
                    e,
                    sels.iter()
                        .map(|s| s.section_heights.len() as u64)
                        .collect(),
                )
            }
            Metric::Noise => return noise_table(p, outs),
            Metric::Interpolation => return interpolation_table(metas, &parameters, &values, outs),
        };
        let rows: Vec<Row> = metas
            .iter()
            .zip(values)
            .zip(errors)
            .zip(sizes)
            .map(|(((m, values), errors), size)| Row {
                node: m.id.clone(),
                values,
                size,
                errors,
            })
            .collect();
        let orders = table::orders(&parameters, &columns, &rows, reference);
        Ok(Output::Comparison(Box::new(Comparison {
            metric: p.metric.name().to_string(),
            parameters,
            columns,
            reference: rows[reference].node.clone(),
            rows,
            orders,
        })))
    }
    /// The table with each variant's wall time (the store's records of its node and everything
    /// upstream), the orders, and plots of error against wall time and against each parameter
    /// (the last two only for errors measured against the finest variant).
    fn artifacts(
        &self,
        ctx: &Ctx,
        _params: &Params,
        output: &Output,
    ) -> Result<Vec<Artifact>, StageError> {
        let c = output.comparison()?;
        let dir = PathBuf::from(crate::node::sanitize(&ctx.node.stage));
        let seconds: Vec<Option<f64>> = c
            .rows
            .iter()
            .map(|r| (ctx.upstream_seconds)(&r.node))
            .collect();
        let mut out = vec![Artifact::new(
            dir.join("compare.csv"),
            c.table_csv(&seconds),
        )];
        // Orders exist only for errors measured against the finest variant (not for edits).
        let converges = c.columns.iter().any(|col| col.against_finest);
        if converges {
            out.push(Artifact::new(dir.join("orders.csv"), c.orders_csv()));
        }
        if c.metric == "interpolation" {
            out.push(Artifact::new(
                dir.join("interpolation.svg"),
                plots::interpolation(c, &ctx.node.id),
            ));
            return Ok(out);
        }
        if c.metric == "noise" {
            // Rows are member distances, not variants: no cost to plot against.
            out.push(Artifact::new(
                dir.join("signal_ratio.svg"),
                plots::signal_ratio(c, &ctx.node.id),
            ));
            return Ok(out);
        }
        for (k, col) in c.columns.iter().enumerate() {
            out.push(Artifact::new(
                dir.join(format!("pareto_{}.svg", col.name)),
                plots::pareto(c, k, &seconds, &ctx.node.id),
            ));
        }
        for (k, p) in c.parameters.iter().enumerate().filter(|_| converges) {
            out.push(Artifact::new(
                dir.join(format!("convergence_{}.svg", crate::node::sanitize(p))),
                plots::convergence(c, k, &ctx.node.id),
            ));
        }
        Ok(out)
    }
    fn exporters(&self) -> &'static [Exporter] {
        &[Exporter {
            format: "csv",
            write: comparison_csv,
        }]
    }
}

/// `wavedb export … --format csv` of a comparison: the table and the observed orders.
fn comparison_csv(output: &Output) -> Result<Vec<Artifact>, StageError> {
    let c = output.comparison()?;
    Ok(vec![
        Artifact::new("compare.csv", c.table_csv(&vec![None; c.rows.len()])),
        Artifact::new("orders.csv", c.orders_csv()),
    ])
}

/// The `interpolation` comparison: one row per triple of members equally spaced in the
/// one swept parameter, `k` steps apart for k = 1, 2, 4, …
fn interpolation_table(
    metas: &[&NodeMeta],
    parameters: &[String],
    values: &[Vec<f64>],
    outs: &[Arc<Output>],
) -> Result<Output, StageError> {
    if parameters.len() != 1 {
        return Err(StageError(format!(
            "metric = \"interpolation\" needs members swept in one parameter, got {}: \
             sweep one scene parameter in the simulations",
            if parameters.is_empty() {
                "none".to_string()
            } else {
                parameters.join(", ")
            }
        )));
    }
    let fields = outs
        .iter()
        .map(|o| o.sdf())
        .collect::<Result<Vec<_>, _>>()?;
    let mut order: Vec<usize> = (0..fields.len()).collect();
    order.sort_by(|&a, &b| values[a][0].total_cmp(&values[b][0]));
    let v = |i: usize| values[order[i]][0];
    let places: Vec<crate::mesh::through::Place> = values
        .iter()
        .map(|v| crate::mesh::through::Place {
            numbers: v.clone(),
            texts: Vec::new(),
        })
        .collect();
    let n = order.len();
    let mut rows = Vec::new();
    let mut k = 1;
    while 2 * k < n {
        for m in k..n - k {
            let (lo, hi) = (v(m) - v(m - k), v(m + k) - v(m));
            if (lo - hi).abs() > 1e-9 * lo.abs().max(hi.abs()) {
                continue;
            }
            let f = |i: usize| fields[order[i]];
            // The other members between the outer two, placed as `mesh` places them
            // with `through = "members"`; the middle one is what they are judged against.
            let inner: Vec<(f64, &Fields)> =
                crate::mesh::through::between(&places, order[m - k], order[m + k])
                    .into_iter()
                    .filter(|&(_, i)| i != order[m])
                    .map(|(t, i)| (t, fields[i]))
                    .collect();
            let errors = compare::interpolation_errors(f(m - k), f(m), f(m + k), &inner)
                .map_err(err)?
                .to_vec();
            rows.push(Row {
                node: metas[order[m]].id.clone(),
                values: vec![v(m), table::tidy(lo)],
                size: f(m).frames() as u64,
                errors,
            });
        }
        k *= 2;
    }
    if rows.is_empty() {
        return Err(StageError(
            "metric = \"interpolation\" needs three members equally spaced in the swept \
             parameter: sweep at least three values"
                .into(),
        ));
    }
    Ok(Output::Comparison(Box::new(Comparison {
        metric: "interpolation".into(),
        parameters: vec![parameters[0].clone(), format!("{}_spacing", parameters[0])],
        columns: compare::interpolation_columns(),
        reference: String::new(),
        rows,
        orders: vec![],
    })))
}

/// The `noise` comparison: one row per distance between members, not per variant.
fn noise_table(p: &CompareParams, outs: &[Arc<Output>]) -> Result<Output, StageError> {
    let dbs = outs
        .iter()
        .map(|o| o.database())
        .collect::<Result<Vec<_>, _>>()?;
    let section = p.section.unwrap_or_default();
    let (label, columns, found) = compare::noise(&dbs, section).map_err(err)?;
    let rows: Vec<Row> = found
        .into_iter()
        .map(|(k, spacing, pairs, errors)| Row {
            node: format!("members {k} apart"),
            values: vec![spacing],
            size: pairs,
            errors,
        })
        .collect();
    Ok(Output::Comparison(Box::new(Comparison {
        metric: p.metric.name().to_string(),
        parameters: vec![format!("{label}_spacing")],
        columns,
        reference: String::new(),
        rows,
        orders: vec![],
    })))
}

fn err(e: CompareError) -> StageError {
    StageError(e.to_string())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn params(t: &str) -> Result<Params, Invalid> {
        Compare.check(&toml::from_str::<toml::Value>(t).unwrap())
    }

    /// A diagonal sweep (no variant finest in both parameters) is refused at the keys that
    /// sweep them.
    #[test]
    fn a_sweep_without_a_finest_variant_points_at_its_keys() {
        use crate::node::SweepSite;
        let meta = |l0: &str, cell: &str| NodeMeta {
            id: format!("sdf[l0={l0},cell={cell}]"),
            stage: "sdf".into(),
            coords: vec![("l0".into(), l0.into()), ("cell".into(), cell.into())],
            sweeps: vec![
                SweepSite {
                    stage: "wave".into(),
                    keys: vec!["stages.wave.l0".into()],
                },
                SweepSite {
                    stage: "grid".into(),
                    keys: vec!["stages.grid.cell".into()],
                },
            ],
            variant: String::new(),
            member: String::new(),
        };
        let (a, b) = (meta("0.02", "0.5"), meta("0.01", "1"));
        let c = resolution_sweep(&[&a, &b], true).unwrap_err();
        assert_eq!(c.path, "inputs");
        assert!(
            c.message.contains("no variant has the smallest value"),
            "{}",
            c.message
        );
        let at: Vec<(&str, &str)> = c
            .upstream
            .iter()
            .map(|s| (s.node.as_str(), s.key.as_str()))
            .collect();
        assert_eq!(
            at,
            [("wave", "stages.wave.l0"), ("grid", "stages.grid.cell")]
        );
        // A product sweep has its finest variant.
        let (c2, d) = (meta("0.01", "0.5"), meta("0.02", "1"));
        assert!(resolution_sweep(&[&a, &b, &c2, &d], true).is_ok());
    }

    #[test]
    fn keys_go_with_their_metric() {
        assert!(params("metric = \"front\"\nexperiment = \"martin-moyce\"").is_ok());
        assert!(params("metric = \"section\"\nsection = 1.0").is_ok());
        let e = params("metric = \"section\"").unwrap_err();
        assert_eq!(e.path, "section");
        let e = params("metric = \"heights\"\nsection = 1.0").unwrap_err();
        assert_eq!(e.path, "section");
        let e = params("metric = \"heights\"\nexperiment = \"martin-moyce\"").unwrap_err();
        assert_eq!(e.path, "experiment");
        let e = params("metric = \"front\"\nt_max = 0").unwrap_err();
        assert_eq!(e.path, "t_max");
        assert!(params("metric = \"speed\"").is_err());
        assert!(params("").is_err());
    }

    #[test]
    fn the_input_must_be_the_metrics_kind() {
        let p = params("metric = \"heights\"").unwrap();
        assert!(Compare.check_inputs(&p, &["features"]).is_ok());
        let e = Compare.check_inputs(&p, &["sdf"]).unwrap_err();
        assert_eq!(e.path, "metric");
        assert!(e.message.contains("`features`"), "{}", e.message);
    }
}
