//! `select`: the user's edit (docs/method.md §4, eqs. 6–8), via [`crate::selection`].

use std::sync::Arc;

use super::facts::{Conflict, PlanCtx};
use super::{
    Artifact, Ctx, Exporter, Facts, Kind, Output, Params, Port, PortMode, StageError, typed,
};
use crate::field::Grid2;
use crate::params::Invalid;
use crate::selection::{self, Inputs, SelectParams};

/// The `select` kind.
pub struct Select;

impl Kind for Select {
    fn name(&self) -> &'static str {
        "select"
    }
    fn version(&self) -> u32 {
        // 2: the selection names the database's members (`member_ids`).
        // 3: and gives every member's arrival shift (`member_shifts`).
        3
    }
    fn ports(&self) -> &'static [Port] {
        &[Port {
            name: "database",
            kinds: &["features"],
            mode: PortMode::Map,
        }]
    }
    fn check(&self, params: &toml::Value) -> Result<Params, Invalid> {
        typed::<SelectParams>(params, |p| {
            p.validate()?;
            // Every database grid starts at the tank's left wall (`field::grid::tank_grid`), so a
            // negative section can be refused from the parameter alone; one beyond the grid's
            // end is refused against the database's facts (`Kind::facts`).
            if p.section < 0.0 {
                return Err(Invalid::new(
                    "section",
                    format!(
                        "must be ≥ 0, got {}: the grid spans the tank from its left wall, x = 0, \
                         to its length",
                        p.section
                    ),
                ));
            }
            Ok(())
        })
    }
    /// Refuses a cross-section outside the database's grid (the tank, from the simulations
    /// upstream), by the rule the node applies when it runs. Passes the database's facts on.
    fn facts(
        &self,
        _ctx: &PlanCtx,
        params: &Params,
        inputs: &[Vec<&Facts>],
    ) -> Result<Facts, Conflict> {
        let Some(db) = inputs[0].first() else {
            return Ok(Facts::default());
        };
        if let (Ok(p), Some(g)) = (params.get::<SelectParams>(), db.grid.as_ref())
            && !section_in_grid(&g.grid, p.section)
        {
            let (a, b) = g.x_span();
            let mut upstream = vec![g.source()];
            let tank = match &db.scene {
                Some(sc) => {
                    upstream.insert(0, sc.source("tank"));
                    format!(
                        " (the {} m tank of `{}` as simulated, in whole spacings of l0 = {} m)",
                        sc.tank[0], sc.node, sc.l0
                    )
                }
                None => String::new(),
            };
            return Err(Conflict::new(
                "section",
                format!(
                    "section = {} lies outside the database's grid, which spans x in [{a}, {b}] m{tank}: \
                     choose a cross-section in that range",
                    p.section
                ),
                upstream,
            ));
        }
        Ok((*db).clone())
    }
    fn run(
        &self,
        ctx: &Ctx,
        params: &Params,
        inputs: &[Vec<Arc<Output>>],
    ) -> Result<Output, StageError> {
        let p: &SelectParams = params.get()?;
        let db = inputs[0][0].database()?;
        let g = db.grid;
        let Some(section) = db.section(p.section) else {
            return Err(StageError(format!(
                "section = {} lies outside the grid, which spans x in [{}, {}]: choose a cross-section inside it (stages.{}.section)",
                p.section,
                g.x(0),
                g.x(g.nx.saturating_sub(1)),
                ctx.node.stage
            )));
        };
        let inputs = Inputs {
            section_heights: &section.max_heights,
            dissimilarity: &db.dissimilarity,
            times: &db.times,
            section_series: &section.series,
            heights: &db.heights,
            nx: g.nx,
        };
        let mut sel = selection::select(p, &inputs).map_err(|e| StageError(e.to_string()))?;
        sel.member_ids = db
            .members
            .iter()
            .map(|id| crate::features::member_label(id).to_string())
            .collect();
        Ok(Output::Selection(Box::new(sel)))
    }
    fn artifacts(
        &self,
        ctx: &Ctx,
        _p: &Params,
        output: &Output,
    ) -> Result<Vec<Artifact>, StageError> {
        let sel = output.selection()?;
        let dir = std::path::PathBuf::from(&ctx.node.variant);
        Ok(vec![
            Artifact::new(
                dir.join("selection.json"),
                serde_json::to_vec_pretty(&selection::to_json(sel)).expect("json"),
            ),
            Artifact::new(dir.join("selection.csv"), selection::slices_csv(sel)),
            Artifact::new(
                dir.join("selection.svg"),
                crate::render::figures::selection_plot(sel, &ctx.node.id),
            ),
        ])
    }
    fn exporters(&self) -> &'static [Exporter] {
        &[
            Exporter {
                format: "json",
                write: selection_json,
            },
            Exporter {
                format: "csv",
                write: selection_csv,
            },
        ]
    }
}

/// True when the cross-section `s` lies on the grid's x range, with the tolerance of
/// [`crate::features::Database::section`] (a billionth of a cell), which the node uses when it
/// runs (test `plan_and_run_agree_on_the_section_range`).
fn section_in_grid(g: &Grid2, s: f64) -> bool {
    if g.nx == 0 || !s.is_finite() || g.cell.is_nan() || g.cell <= 0.0 {
        return false;
    }
    let a = (s - g.origin[0]) / g.cell;
    a >= -1e-9 && a <= (g.nx - 1) as f64 + 1e-9
}

/// `wavedb export … --format json` of a selection.
fn selection_json(output: &Output) -> Result<Vec<Artifact>, StageError> {
    let sel = output.selection()?;
    Ok(vec![Artifact::new(
        "selection.json",
        serde_json::to_vec_pretty(&selection::to_json(sel)).expect("json"),
    )])
}

/// `wavedb export … --format csv` of a selection: a row a slice.
fn selection_csv(output: &Output) -> Result<Vec<Artifact>, StageError> {
    Ok(vec![Artifact::new(
        "selection.csv",
        selection::slices_csv(output.selection()?),
    )])
}
