//! `render` and `report`: preview pictures of each variant and the run's summary (the paper's
//! Fig. 7 composite, metric tables and plots), via [`crate::render`].

use std::sync::Arc;

use serde::{Deserialize, Serialize};

use super::facts::{Conflict, PlanCtx, Source};
use super::{Artifact, Ctx, Facts, Kind, Output, Params, Port, PortMode, StageError, typed};
use crate::params::{Invalid, check_range};
use crate::render::{self, Camera, Chart, Image, Series, Style};

/// A picture kept raw so that `report` can compose it.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct Picture {
    /// Width in pixels.
    pub width: u32,
    /// Height in pixels.
    pub height: u32,
    /// RGB bytes.
    #[serde(with = "serde_bytes")]
    pub rgb: Vec<u8>,
}

impl From<&Image> for Picture {
    fn from(i: &Image) -> Self {
        Picture {
            width: i.width,
            height: i.height,
            rgb: i.rgb.clone(),
        }
    }
}

impl Picture {
    fn image(&self) -> Image {
        Image {
            width: self.width,
            height: self.height,
            rgb: self.rgb.clone(),
        }
    }
}

/// What one variant's edit achieved, for the run's summary.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct VariantSummary {
    /// Sweep coordinates of the variant (label, value).
    pub coords: Vec<(String, String)>,
    /// α.
    pub alpha: f64,
    /// Number of slices.
    pub slices: usize,
    /// `greedy` or `optimal`.
    pub method: String,
    /// `none` or `arrival`.
    pub align: String,
    /// Objective S of eq. 7.
    pub objective: f64,
    /// RMS shape error at the peak (m).
    pub peak_error: f64,
    /// RMS shape error at the best single instant (m).
    pub simultaneous_error: f64,
    /// Seam measure at the section (m).
    pub seam: f64,
    /// Seam measure over the whole tank (m).
    pub seam_field: f64,
}

/// Output of `render` and `report`.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct ImageSet {
    /// Encoded files: name and bytes.
    pub files: Vec<(String, serde_bytes::ByteBuf)>,
    /// Frame thumbnails (for the composite) and their labels.
    pub thumbs: Vec<(String, Picture)>,
    /// The variant's metrics (`render` only).
    pub summary: Option<VariantSummary>,
}

/// Parameters of `render`.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields, default)]
pub struct RenderParams {
    /// How many frames to preview, evenly spaced over the meshed frames (default 4). They are
    /// taken from the preview meshes the `mesh` stage keeps (its `preview`, default 4), so
    /// this may not exceed that.
    pub frames: usize,
    /// Picture width in pixels (default 480); height is 3/4 of it.
    pub width: u32,
    /// Camera; default: a 3/4 view from the front-right-above framing the tank.
    pub camera: Option<Camera>,
}

impl Default for RenderParams {
    fn default() -> Self {
        RenderParams {
            frames: 4,
            width: 480,
            camera: None,
        }
    }
}

/// The `render` kind.
pub struct Render;

impl Kind for Render {
    fn name(&self) -> &'static str {
        "render"
    }
    fn version(&self) -> u32 {
        // 3: a lowercase `l` and a digit `1` unlike each other and `I` in the pictures' labels.
        // 4: a chart's legend takes the corner of the plot that covers the least data.
        // 5: when every corner covers data, the y range grows to make room above it.
        // 6: a log axis spanning less than a decade is labelled in linear steps.
        // 7: markers at the range's ends drawn whole; the nearer of two tick steps; the
        //    quantities and units named (render::DRAWING_VERSION 4).
        // 8: lettering in Inter; the metrics chart as SVG (DRAWING_VERSION 5).
        8
    }
    /// Its pictures are drawn by `run` and stored in the output ([`Kind::version`] covers
    /// their drawing); the files are copies of them.
    fn files_version(&self) -> u32 {
        0
    }
    fn ports(&self) -> &'static [Port] {
        &[
            Port {
                name: "meshes",
                kinds: &["mesh"],
                mode: PortMode::Map,
            },
            Port {
                name: "selection",
                kinds: &["select"],
                mode: PortMode::Map,
            },
        ]
    }
    fn check(&self, params: &toml::Value) -> Result<Params, Invalid> {
        typed::<RenderParams>(params, |p| {
            check_range("frames", p.frames as f64, 1.0, 64.0)?;
            check_range("width", p.width as f64, 64.0, 4096.0)?;
            match &p.camera {
                Some(c) => c
                    .validate()
                    .map_err(|e| Invalid::new(format!("camera.{}", e.path), e.message)),
                None => Ok(()),
            }
        })
    }
    /// Refuses more frames than the `mesh` stage upstream keeps preview meshes for, by the
    /// rule the node applies when it runs.
    fn facts(
        &self,
        _ctx: &PlanCtx,
        params: &Params,
        inputs: &[Vec<&Facts>],
    ) -> Result<Facts, Conflict> {
        let (Ok(p), Some(m)) = (
            params.get::<RenderParams>(),
            inputs[0].first().and_then(|f| f.meshes.as_ref()),
        ) else {
            return Ok(Facts::default());
        };
        let wanted = p.frames.min(m.meshed);
        if wanted > m.kept {
            let fewer = if m.kept > 0 {
                format!(", or at most `frames = {}` here", m.kept)
            } else {
                String::new()
            };
            return Err(Conflict::new(
                "frames",
                format!(
                    "frames = {} asks for {wanted} preview frames but `{}` keeps {} preview \
                     meshes (preview = {} over {} meshed frames): set `preview = {wanted}` (or \
                     more) in stage `{}`{fewer}",
                    p.frames, m.node, m.kept, m.preview, m.meshed, m.stage
                ),
                vec![Source {
                    node: m.node.clone(),
                    key: format!("stages.{}.preview", m.stage),
                }],
            ));
        }
        Ok(Facts::default())
    }
    fn run(
        &self,
        ctx: &Ctx,
        params: &Params,
        inputs: &[Vec<Arc<Output>>],
    ) -> Result<Output, StageError> {
        let p: &RenderParams = params.get()?;
        let seq = inputs[0][0].meshes()?;
        let sel = inputs[1][0].selection()?;
        // `mesh` keeps the meshes of `preview` frames spread over the sequence; with as many
        // frames here those are the frames shown, with fewer an even spread of them.
        let kept = seq.previews.len();
        let wanted = p.frames.min(seq.frames.len());
        if wanted > kept {
            return Err(StageError(format!(
                "render shows {wanted} frames but the mesh stage keeps {kept} preview meshes: \
                 set `preview = {wanted}` (or more) in the mesh stage, or fewer `frames` here"
            )));
        }
        let picks: Vec<&(usize, crate::mesh::Mesh)> = crate::mesh::spread(kept, wanted)
            .into_iter()
            .map(|j| &seq.previews[j])
            .collect();
        let (w, h) = (p.width, p.width * 3 / 4);
        let camera = p
            .camera
            .clone()
            .unwrap_or_else(|| Camera::looking_at_box(seq.bounds.0, seq.bounds.1, w, h));
        let mut files = Vec::new();
        let mut thumbs = Vec::new();
        let mut cells = Vec::new();
        for (i, mesh) in picks {
            let i = *i;
            let title = format!("t = {:.3} s", seq.times[i]);
            let img = render::shade_mesh(mesh, &camera, Some(seq.bounds), &title);
            files.push((
                format!("frame_{:04}.png", seq.frames[i]),
                serde_bytes::ByteBuf::from(img.to_png()),
            ));
            thumbs.push((title, Picture::from(&img)));
            cells.push(img);
        }
        let labels: Vec<String> = thumbs.iter().map(|t| t.0.clone()).collect();
        let sheet = render::compose_grid(&cells, cells.len().max(1), &[], &labels, &ctx.node.id);
        files.push((
            "contact_sheet.png".into(),
            serde_bytes::ByteBuf::from(sheet.to_png()),
        ));
        let summary = VariantSummary {
            coords: ctx.node.coords.clone(),
            alpha: sel.alpha,
            slices: sel.slices.len(),
            method: format!("{:?}", sel.method).to_lowercase(),
            align: format!("{:?}", sel.align).to_lowercase(),
            objective: sel.objective,
            peak_error: sel.metrics.peak_error,
            simultaneous_error: sel.metrics.simultaneous_error,
            seam: sel.metrics.seam,
            seam_field: sel.metrics.seam_field,
        };
        Ok(Output::Images(Box::new(ImageSet {
            files,
            thumbs,
            summary: Some(summary),
        })))
    }
    fn artifacts(
        &self,
        ctx: &Ctx,
        _p: &Params,
        output: &Output,
    ) -> Result<Vec<Artifact>, StageError> {
        let set = output.images()?;
        let dir = std::path::PathBuf::from(&ctx.node.variant).join("preview");
        Ok(set
            .files
            .iter()
            .map(|(n, b)| Artifact::new(dir.join(n), b.to_vec()))
            .collect())
    }
}

/// The `report` kind: gathers every rendered variant.
pub struct Report;

impl Kind for Report {
    fn name(&self) -> &'static str {
        "report"
    }
    fn version(&self) -> u32 {
        // 3: a lowercase `l` and a digit `1` unlike each other and `I` in the pictures' labels.
        // 4: a chart's legend takes the corner of the plot that covers the least data.
        // 5: when every corner covers data, the y range grows to make room above it.
        // 6: a log axis spanning less than a decade is labelled in linear steps.
        // 7: markers at the range's ends drawn whole; the nearer of two tick steps; the
        //    quantities and units named (render::DRAWING_VERSION 4).
        // 8: lettering in Inter; the metrics chart as SVG (DRAWING_VERSION 5).
        8
    }
    /// Its pictures are drawn by `run` and stored in the output ([`Kind::version`] covers
    /// their drawing); the files are copies of them.
    fn files_version(&self) -> u32 {
        0
    }
    fn ports(&self) -> &'static [Port] {
        &[Port {
            name: "renders",
            kinds: &["render"],
            mode: PortMode::All,
        }]
    }
    fn check(&self, params: &toml::Value) -> Result<Params, Invalid> {
        typed::<super::NoParams>(params, |_| Ok(()))
    }
    fn run(
        &self,
        ctx: &Ctx,
        _params: &Params,
        inputs: &[Vec<Arc<Output>>],
    ) -> Result<Output, StageError> {
        let mut rows = Vec::new();
        let mut cells = Vec::new();
        let mut row_labels = Vec::new();
        let mut col_labels = Vec::new();
        let mut columns = 0;
        for (meta, out) in ctx.inputs[0].iter().zip(&inputs[0]) {
            let set = out.images()?;
            if let Some(s) = &set.summary {
                rows.push(s.clone());
            }
            if columns == 0 {
                columns = set.thumbs.len();
                col_labels = set.thumbs.iter().map(|t| t.0.clone()).collect();
            }
            if set.thumbs.len() == columns && columns > 0 {
                row_labels.push(
                    meta.coords
                        .iter()
                        .map(|(l, v)| format!("{l}={v}"))
                        .collect::<Vec<_>>()
                        .join(" "),
                );
                cells.extend(set.thumbs.iter().map(|t| t.1.image()));
            }
        }
        let mut files = Vec::new();
        if columns > 0 {
            let comp = render::compose_grid(
                &cells,
                columns,
                &row_labels,
                &col_labels,
                "variants (rows) over time (columns)",
            );
            files.push((
                "composite.png".into(),
                serde_bytes::ByteBuf::from(comp.to_png()),
            ));
        }
        files.push((
            "metrics.csv".into(),
            serde_bytes::ByteBuf::from(metrics_csv(&rows).into_bytes()),
        ));
        files.push((
            "metrics.svg".into(),
            serde_bytes::ByteBuf::from(metrics_plot(&rows).finish().into_bytes()),
        ));
        Ok(Output::Images(Box::new(ImageSet {
            files,
            thumbs: vec![],
            summary: None,
        })))
    }
    fn artifacts(
        &self,
        _ctx: &Ctx,
        _p: &Params,
        output: &Output,
    ) -> Result<Vec<Artifact>, StageError> {
        let set = output.images()?;
        Ok(set
            .files
            .iter()
            .map(|(n, b)| Artifact::new(std::path::Path::new("summary").join(n), b.to_vec()))
            .collect())
    }
}

fn metrics_csv(rows: &[VariantSummary]) -> String {
    let mut s = String::from(
        "variant,alpha,slices,method,align,objective,peak_error,simultaneous_error,seam,seam_field\n",
    );
    for r in rows {
        let v: Vec<String> = r.coords.iter().map(|(l, v)| format!("{l}={v}")).collect();
        s.push_str(&format!(
            "{},{},{},{},{},{},{},{},{},{}\n",
            v.join(" "),
            r.alpha,
            r.slices,
            r.method,
            r.align,
            r.objective,
            r.peak_error,
            r.simultaneous_error,
            r.seam,
            r.seam_field
        ));
    }
    s
}

/// Shape error, simultaneous error and seam against α, one line per (slices, method, align).
fn metrics_plot(rows: &[VariantSummary]) -> render::Svg {
    let palette = [
        [220, 40, 40],
        [40, 80, 220],
        [40, 160, 60],
        [200, 120, 20],
        [140, 40, 180],
        [20, 150, 160],
    ];
    let mut groups: Vec<(String, Vec<&VariantSummary>)> = Vec::new();
    for r in rows {
        let g = format!("L={} {} {}", r.slices, r.method, r.align);
        match groups.iter_mut().find(|x| x.0 == g) {
            Some(x) => x.1.push(r),
            None => groups.push((g, vec![r])),
        }
    }
    let panel = |title: &str, y_label: &str, f: &dyn Fn(&VariantSummary) -> f64| {
        let series = groups
            .iter()
            .enumerate()
            .map(|(i, (name, rs))| {
                let mut pts: Vec<(f64, f64)> = rs.iter().map(|r| (r.alpha, f(r))).collect();
                pts.sort_by(|a, b| a.0.total_cmp(&b.0));
                Series {
                    name: name.clone(),
                    color: palette[i % palette.len()],
                    points: pts,
                    style: Style::LineMarkers,
                }
            })
            .collect();
        render::line_chart_svg(&Chart {
            title: title.into(),
            x_label: "alpha".into(),
            y_label: y_label.into(),
            series,
            x_range: Some((0.0, 1.0)),
            y_range: None,
            vlines: vec![],
            log_x: false,
            log_y: false,
            width: 480,
            height: 320,
        })
    };
    let cells = vec![
        panel("shape error at the peak", "rms height error [m]", &|r| {
            r.peak_error
        }),
        panel("simultaneous shape error", "rms height error [m]", &|r| {
            r.simultaneous_error
        }),
        panel("seam at the section", "seam [m]", &|r| r.seam),
        panel("seam over the tank", "seam [m]", &|r| r.seam_field),
    ];
    render::compose_svg(cells, 2, "edit quality against alpha")
}
