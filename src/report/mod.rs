//! Reports from bags: the metrics summary (the same JSON as `riskshare run`, recomputed
//! from the bags alone), the paper's figures as PNG, and a short markdown page; and the
//! CBF-inspired risk map ([`riskmap`]); the one-file HTML replay ([`view`]).

pub mod cli;
pub mod plots;
pub mod riskmap;
pub mod view;

pub use cli::{ReportArgs, RiskmapArgs, cli_report, cli_riskmap};
pub use view::{ViewArgs, cli_view};

use crate::bag::{BagError, Trace, read_trace};
use crate::metrics::RunSummary;
use plotters::coord::Shift;
use plotters::prelude::{BitMapBackend, DrawingArea, IntoDrawingArea};
use plotters::style::FontStyle;
use std::path::{Path, PathBuf};

/// A PNG canvas of `size` pixels drawn into `out`. Text is drawn with DejaVu Sans,
/// compiled into the binary (the `dejavu` crate) and registered with plotters on first
/// use, so figures need no system fonts or fontconfig.
pub fn png_canvas(out: &Path, size: (u32, u32)) -> DrawingArea<BitMapBackend<'_>, Shift> {
    static FONTS: std::sync::Once = std::sync::Once::new();
    FONTS.call_once(|| {
        for (style, bytes) in [
            (FontStyle::Normal, dejavu::sans::regular()),
            (FontStyle::Bold, dejavu::sans::bold()),
        ] {
            if plotters::style::register_font("sans-serif", style, bytes).is_err() {
                tracing::warn!("the embedded font could not be registered; text is left out");
            }
        }
    });
    BitMapBackend::new(out, size).into_drawing_area()
}

/// The bags of a report, read and grouped.
#[derive(Debug)]
pub struct Report {
    /// Every bag's trace, in the order given.
    pub traces: Vec<Trace>,
}

impl Report {
    /// Reads every bag. A truncated bag is used as far as it could be read (its trace
    /// says so); any other problem is an error naming the bag.
    pub fn read(bags: &[PathBuf]) -> Result<Report, BagError> {
        let traces = bags
            .iter()
            .map(|p| read_trace(p))
            .collect::<Result<Vec<_>, _>>()?;
        Ok(Report { traces })
    }

    /// The `(scenario, controller)` groups, in order of first appearance.
    pub fn groups(&self) -> Vec<(String, String)> {
        let mut out: Vec<(String, String)> = Vec::new();
        for t in &self.traces {
            let key = (t.run.scenario.clone(), t.run.controller.clone());
            if !out.contains(&key) {
                out.push(key);
            }
        }
        out
    }

    /// One [`RunSummary`] per `(scenario, controller)` group, trials in seed order:
    /// exactly what `riskshare run` prints for the same trials.
    pub fn summaries(&self) -> Vec<RunSummary> {
        self.groups()
            .into_iter()
            .map(|(scenario, controller)| {
                let mut trials: Vec<_> = self
                    .traces
                    .iter()
                    .filter(|t| t.run.scenario == scenario && t.run.controller == controller)
                    .map(|t| t.summary())
                    .collect();
                trials.sort_by_key(|t| t.seed);
                RunSummary {
                    scenario,
                    controller,
                    trials,
                }
            })
            .collect()
    }
}

/// The summary document: a single [`RunSummary`] object when every bag is of one
/// scenario and controller (the `riskshare run` format), else a list of them.
pub fn summary_json(summaries: &[RunSummary]) -> serde_json::Result<String> {
    match summaries {
        [one] => serde_json::to_string_pretty(one),
        many => serde_json::to_string_pretty(many),
    }
}

/// `path` relative to `dir` when it lies inside it, for links in report.md.
pub(crate) fn relative(path: &Path, dir: &Path) -> String {
    path.strip_prefix(dir).unwrap_or(path).display().to_string()
}
