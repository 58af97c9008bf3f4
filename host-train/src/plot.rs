//! Figures with `plotters`: every figure is written twice, as
//! `<stem>.png` (plotters' rasteriser, with DejaVu Sans embedded so that no
//! system font library is needed) and `<stem>.svg`.
//!
//! - [`Curves`]: learning curves with a band (Figs. 3 and 6);
//! - [`Bars`]: panels of bars with error bars (Fig. 4);
//! - [`Sweep`]: panels of lines against `N` (Fig. 5);
//! - [`Trajectories`]: flown paths over the area (Fig. 7, `plot trajectory`).

use std::path::{Path, PathBuf};

use plotters::coord::Shift;
use plotters::prelude::*;

/// Why a figure could not be drawn.
#[derive(Debug, thiserror::Error)]
#[error("{file}: {message}")]
pub struct PlotError {
    /// The figure's file.
    pub file: PathBuf,
    /// What the backend said.
    pub message: String,
}

type Drawn = Result<(), String>;

fn err<E: std::error::Error + Send + Sync>(e: DrawingAreaErrorKind<E>) -> String {
    e.to_string()
}

/// A figure that draws itself on any backend.
pub trait Figure {
    /// Pixel size.
    fn size(&self) -> (u32, u32);
    /// Draws on `root` (already white).
    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> Drawn;
}

pub(crate) fn font() {
    static ONCE: std::sync::Once = std::sync::Once::new();
    ONCE.call_once(|| {
        // the embedded font is valid TrueType: a failure here is a build defect
        plotters::style::register_font("sans-serif", FontStyle::Normal, dejavu::sans::regular())
            .map_err(|_| ())
            .expect("DejaVu Sans parses");
    });
}

/// Writes `fig` as `<stem>.png` and `<stem>.svg`; returns both paths.
pub fn render(stem: &Path, fig: &impl Figure) -> Result<[PathBuf; 2], PlotError> {
    font();
    let png = stem.with_extension("png");
    let svg = stem.with_extension("svg");
    let wrap = |file: &Path| {
        let file = file.to_owned();
        move |message: String| PlotError { file, message }
    };
    {
        let root = BitMapBackend::new(&png, fig.size()).into_drawing_area();
        root.fill(&WHITE).map_err(err).map_err(wrap(&png))?;
        fig.draw(&root).map_err(wrap(&png))?;
        root.present().map_err(err).map_err(wrap(&png))?;
    }
    {
        let root = SVGBackend::new(&svg, fig.size()).into_drawing_area();
        root.fill(&WHITE).map_err(err).map_err(wrap(&svg))?;
        fig.draw(&root).map_err(wrap(&svg))?;
        root.present().map_err(err).map_err(wrap(&svg))?;
    }
    Ok([png, svg])
}

/// The colour of a variant: fixed per name so that every figure agrees.
pub fn colour(variant: &str) -> RGBColor {
    match variant {
        "sac-ppv" => RGBColor(214, 39, 40),
        "sac" => RGBColor(31, 119, 180),
        "td3" => RGBColor(44, 160, 44),
        "tqc" => RGBColor(148, 103, 189),
        "ppo" => RGBColor(255, 127, 14),
        "sac+pfam" => RGBColor(23, 190, 207),
        "sac+per" => RGBColor(188, 189, 34),
        "sac+vrc" => RGBColor(140, 86, 75),
        "tour" => RGBColor(90, 90, 90),
        "greedy" => RGBColor(160, 160, 160),
        _ => RGBColor(0, 0, 0),
    }
}

/// A tick label: no trailing `.0` on large values, three decimals on small.
fn tick(v: &f64) -> String {
    let a = v.abs();
    if a < 1e-12 {
        "0".into()
    } else if a >= 100.0 || *v == v.round() && a >= 1.0 {
        format!("{v:.0}")
    } else if a >= 1.0 {
        format!("{v:.1}")
    } else {
        format!("{v:.3}")
    }
}

fn label_font() -> (&'static str, u32) {
    ("sans-serif", 16)
}

fn span(lo: f64, hi: f64) -> (f64, f64) {
    let (lo, hi) = if lo.is_finite() && hi.is_finite() {
        (lo, hi)
    } else {
        (0.0, 1.0)
    };
    let pad = ((hi - lo).abs() * 0.06).max(1e-9 + hi.abs() * 0.01);
    (lo - pad, hi + pad)
}

/// The ranges of `lines`' points: `(x_min, x_max, lo_min, hi_max)`
/// (infinite for no points).
fn bounds(lines: &[Line]) -> (f64, f64, f64, f64) {
    lines.iter().flat_map(|l| &l.points).fold(
        (
            f64::INFINITY,
            f64::NEG_INFINITY,
            f64::INFINITY,
            f64::NEG_INFINITY,
        ),
        |(x0, x1, lo, hi), p| (x0.min(p.0), x1.max(p.0), lo.min(p.2), hi.max(p.3)),
    )
}

/// One line with a band: `(x, y, lo, hi)`.
pub struct Line {
    /// Legend name.
    pub name: String,
    /// Colour key ([`colour`]).
    pub key: String,
    /// Points.
    pub points: Vec<(f64, f64, f64, f64)>,
}

/// Lines with bands on one pair of axes.
pub struct Curves {
    /// Title.
    pub title: String,
    /// x-axis label with unit.
    pub x_label: String,
    /// y-axis label with unit.
    pub y_label: String,
    /// The lines.
    pub lines: Vec<Line>,
}

impl Figure for Curves {
    fn size(&self) -> (u32, u32) {
        (1000, 620)
    }

    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> Drawn {
        let (_, x_max, lo, hi) = bounds(&self.lines);
        let x_max = x_max.max(1.0);
        let (lo, hi) = span(lo, hi);
        let mut chart = ChartBuilder::on(root)
            .caption(&self.title, ("sans-serif", 20))
            .margin(12)
            .x_label_area_size(48)
            .y_label_area_size(80)
            .build_cartesian_2d(0.0..x_max, lo..hi)
            .map_err(err)?;
        chart
            .configure_mesh()
            .x_desc(&self.x_label)
            .y_desc(&self.y_label)
            .x_label_formatter(&tick)
            .y_label_formatter(&tick)
            .label_style(label_font())
            .draw()
            .map_err(err)?;
        for l in &self.lines {
            let c = colour(&l.key);
            let mut band: Vec<(f64, f64)> = l.points.iter().map(|p| (p.0, p.3)).collect();
            band.extend(l.points.iter().rev().map(|p| (p.0, p.2)));
            chart
                .draw_series(std::iter::once(Polygon::new(band, c.mix(0.18).filled())))
                .map_err(err)?;
            chart
                .draw_series(LineSeries::new(
                    l.points.iter().map(|p| (p.0, p.1)),
                    c.stroke_width(2),
                ))
                .map_err(err)?
                .label(&l.name)
                .legend(move |(x, y)| {
                    PathElement::new(vec![(x, y), (x + 24, y)], c.stroke_width(3))
                });
        }
        chart
            .configure_series_labels()
            .position(SeriesLabelPosition::LowerRight)
            .label_font(label_font())
            .background_style(WHITE.mix(0.85))
            .border_style(BLACK)
            .draw()
            .map_err(err)
    }
}

/// One bar: name, colour key, mean, interval.
pub struct Bar {
    /// Axis label.
    pub name: String,
    /// Colour key ([`colour`]).
    pub key: String,
    /// Height.
    pub mean: f64,
    /// Error bar's lower end.
    pub lo: f64,
    /// Error bar's upper end.
    pub hi: f64,
}

/// Rows and columns for `n` panels: one row up to three, then rows of three.
fn grid(n: usize) -> (usize, usize) {
    let n = n.max(1);
    if n <= 3 {
        (1, n)
    } else {
        (n.div_ceil(3), 3)
    }
}

/// Panels of bars, up to three side by side (more wrap onto further rows).
pub struct Bars {
    /// Title over the panels.
    pub title: String,
    /// Each panel: y-axis label with unit, bars.
    pub panels: Vec<(String, Vec<Bar>)>,
}

impl Figure for Bars {
    fn size(&self) -> (u32, u32) {
        let (rows, cols) = grid(self.panels.len());
        (560 * cols as u32, 40 + 520 * rows as u32)
    }

    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> Drawn {
        let root = root.titled(&self.title, ("sans-serif", 20)).map_err(err)?;
        let areas = root.split_evenly(grid(self.panels.len()));
        for (area, (y_label, bars)) in areas.iter().zip(&self.panels) {
            let k = bars.len();
            let hi = bars.iter().map(|b| b.hi.max(b.mean)).fold(0.0, f64::max);
            let lo = bars.iter().map(|b| b.lo.min(b.mean)).fold(0.0, f64::min);
            let (lo, hi) = span(lo, hi);
            let names: Vec<String> = bars.iter().map(|b| b.name.clone()).collect();
            let mut chart = ChartBuilder::on(area)
                .margin(12)
                .x_label_area_size(48)
                .y_label_area_size(80)
                .build_cartesian_2d((0..k).into_segmented(), lo.min(0.0)..hi)
                .map_err(err)?;
            let fmt = |v: &SegmentValue<usize>| match v {
                SegmentValue::CenterOf(i) => names.get(*i).cloned().unwrap_or_default(),
                _ => String::new(),
            };
            chart
                .configure_mesh()
                .disable_x_mesh()
                .x_labels(k + 1)
                .x_label_formatter(&fmt)
                .y_desc(y_label)
                .y_label_formatter(&tick)
                .label_style(label_font())
                .draw()
                .map_err(err)?;
            for (i, b) in bars.iter().enumerate() {
                let c = colour(&b.key);
                let mut r = Rectangle::new(
                    [
                        (SegmentValue::Exact(i), 0.0),
                        (SegmentValue::Exact(i + 1), b.mean),
                    ],
                    c.mix(0.85).filled(),
                );
                r.set_margin(0, 0, 8, 8);
                chart.draw_series(std::iter::once(r)).map_err(err)?;
                chart
                    .draw_series(std::iter::once(ErrorBar::new_vertical(
                        SegmentValue::CenterOf(i),
                        b.lo,
                        b.mean,
                        b.hi,
                        BLACK.stroke_width(2),
                        14,
                    )))
                    .map_err(err)?;
            }
        }
        Ok(())
    }
}

/// Panels of lines against a shared x (Fig. 5: `N`), up to three side by
/// side (more wrap onto further rows).
pub struct Sweep {
    /// Title over the panels.
    pub title: String,
    /// x-axis label.
    pub x_label: String,
    /// Each panel: y-axis label with unit, lines (points `(x, y, lo, hi)`).
    pub panels: Vec<(String, Vec<Line>)>,
}

impl Figure for Sweep {
    fn size(&self) -> (u32, u32) {
        let (rows, cols) = grid(self.panels.len());
        (520 * cols as u32, 40 + 520 * rows as u32)
    }

    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> Drawn {
        let root = root.titled(&self.title, ("sans-serif", 20)).map_err(err)?;
        let areas = root.split_evenly(grid(self.panels.len()));
        for (area, (y_label, lines)) in areas.iter().zip(&self.panels) {
            let (x_lo, x_hi, lo, hi) = bounds(lines);
            let (x_lo, x_hi) = span(x_lo, x_hi);
            let (lo, hi) = span(lo, hi);
            let mut chart = ChartBuilder::on(area)
                .margin(12)
                .x_label_area_size(48)
                .y_label_area_size(80)
                .build_cartesian_2d(x_lo..x_hi, lo..hi)
                .map_err(err)?;
            chart
                .configure_mesh()
                .x_desc(&self.x_label)
                .y_desc(y_label)
                .x_label_formatter(&tick)
                .y_label_formatter(&tick)
                .label_style(label_font())
                .draw()
                .map_err(err)?;
            for l in lines {
                let c = colour(&l.key);
                let baseline = l.key == "tour" || l.key == "greedy";
                let style = if baseline {
                    c.stroke_width(1)
                } else {
                    c.stroke_width(2)
                };
                chart
                    .draw_series(LineSeries::new(l.points.iter().map(|p| (p.0, p.1)), style))
                    .map_err(err)?
                    .label(&l.name)
                    .legend(move |(x, y)| {
                        PathElement::new(vec![(x, y), (x + 24, y)], c.stroke_width(3))
                    });
                chart
                    .draw_series(
                        l.points.iter().map(|p| {
                            ErrorBar::new_vertical(p.0, p.2, p.1, p.3, c.stroke_width(1), 8)
                        }),
                    )
                    .map_err(err)?;
                chart
                    .draw_series(
                        l.points
                            .iter()
                            .map(|p| Circle::new((p.0, p.1), 3, c.filled())),
                    )
                    .map_err(err)?;
            }
            chart
                .configure_series_labels()
                .position(SeriesLabelPosition::UpperLeft)
                .label_font(("sans-serif", 13))
                .background_style(WHITE.mix(0.85))
                .border_style(BLACK)
                .draw()
                .map_err(err)?;
        }
        Ok(())
    }
}

/// One flown path over the area.
#[derive(Clone, Debug, PartialEq)]
pub struct Track {
    /// Panel title.
    pub title: String,
    /// Area width and height, m.
    pub area_m: [f32; 2],
    /// BLS positions, m.
    pub sensors: Vec<[f32; 2]>,
    /// Coverage radius `sqrt(D_max^2 - z^2)`, m.
    pub radius_m: f32,
    /// UAV positions: the start, then one per slot, m.
    pub path: Vec<[f32; 2]>,
    /// Per slot (`path[k + 1]`): whether data flowed; `None` where the
    /// source has no data column (a bridge log).
    pub data: Option<Vec<bool>>,
}

/// Side-by-side trajectory panels.
pub struct Trajectories {
    /// Title over the panels.
    pub title: String,
    /// The panels.
    pub tracks: Vec<Track>,
}

impl Figure for Trajectories {
    fn size(&self) -> (u32, u32) {
        (600 * self.tracks.len().max(1) as u32, 660)
    }

    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> Drawn {
        use plotters::style::colors::colormaps::ViridisRGB;
        let root = root.titled(&self.title, ("sans-serif", 20)).map_err(err)?;
        let areas = root.split_evenly((1, self.tracks.len().max(1)));
        for (area, t) in areas.iter().zip(&self.tracks) {
            let (w, h) = (t.area_m[0] as f64, t.area_m[1] as f64);
            let mut chart = ChartBuilder::on(area)
                .caption(&t.title, ("sans-serif", 17))
                .margin(12)
                .x_label_area_size(44)
                .y_label_area_size(56)
                .build_cartesian_2d(0.0..w, 0.0..h)
                .map_err(err)?;
            chart
                .configure_mesh()
                .x_desc("x (m)")
                .y_desc("y (m)")
                .x_label_formatter(&tick)
                .y_label_formatter(&tick)
                .label_style(("sans-serif", 14))
                .draw()
                .map_err(err)?;
            let r = t.radius_m as f64;
            for s in &t.sensors {
                let (cx, cy) = (s[0] as f64, s[1] as f64);
                let ring: Vec<(f64, f64)> = (0..=64)
                    .map(|k| {
                        let a = k as f64 / 64.0 * std::f64::consts::TAU;
                        (
                            (cx + r * a.cos()).clamp(0.0, w),
                            (cy + r * a.sin()).clamp(0.0, h),
                        )
                    })
                    .collect();
                chart
                    .draw_series(std::iter::once(Polygon::new(
                        ring.clone(),
                        RGBColor(120, 160, 220).mix(0.10).filled(),
                    )))
                    .map_err(err)?;
                chart
                    .draw_series(std::iter::once(PathElement::new(
                        ring,
                        RGBColor(120, 160, 220).mix(0.6),
                    )))
                    .map_err(err)?;
            }
            chart
                .draw_series(
                    t.sensors.iter().map(|s| {
                        TriangleMarker::new((s[0] as f64, s[1] as f64), 6, BLACK.filled())
                    }),
                )
                .map_err(err)?
                .label("BLS (coverage circle)")
                .legend(|(x, y)| TriangleMarker::new((x + 10, y), 6, BLACK.filled()));
            let k = t.path.len().saturating_sub(1).max(1) as f64;
            for (i, seg) in t.path.windows(2).enumerate() {
                let c = ViridisRGB::get_color(i as f64 / k);
                chart
                    .draw_series(std::iter::once(PathElement::new(
                        vec![
                            (seg[0][0] as f64, seg[0][1] as f64),
                            (seg[1][0] as f64, seg[1][1] as f64),
                        ],
                        c.stroke_width(2),
                    )))
                    .map_err(err)?;
            }
            if let Some(data) = &t.data {
                chart
                    .draw_series(
                        data.iter()
                            .zip(t.path.iter().skip(1))
                            .filter(|(d, _)| **d)
                            .map(|(_, p)| Circle::new((p[0] as f64, p[1] as f64), 3, RED.filled())),
                    )
                    .map_err(err)?
                    .label("slot with data collected")
                    .legend(|(x, y)| Circle::new((x + 10, y), 3, RED.filled()));
            }
            if let Some(p) = t.path.first() {
                chart
                    .draw_series(std::iter::once(Cross::new(
                        (p[0] as f64, p[1] as f64),
                        7,
                        BLACK.stroke_width(2),
                    )))
                    .map_err(err)?
                    .label("start (path: dark = early, yellow = late)")
                    .legend(|(x, y)| Cross::new((x + 10, y), 6, BLACK.stroke_width(2)));
            }
            chart
                .configure_series_labels()
                .position(SeriesLabelPosition::UpperRight)
                .label_font(("sans-serif", 12))
                .background_style(WHITE.mix(0.85))
                .border_style(BLACK)
                .draw()
                .map_err(err)?;
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn track() -> Track {
        Track {
            title: "t".into(),
            area_m: [400.0, 400.0],
            sensors: vec![[50.0, 60.0], [300.0, 310.0]],
            radius_m: 51.8,
            path: vec![[100.0, 100.0], [110.0, 100.0], [120.0, 105.0]],
            data: Some(vec![false, true]),
        }
    }

    #[test]
    fn every_figure_renders_as_png_and_svg() {
        let dir = std::env::temp_dir().join(format!("aerocharge-plot-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let line = |k: &str| Line {
            name: k.to_uppercase(),
            key: k.into(),
            points: (0..10)
                .map(|i| (i as f64, i as f64, i as f64 - 1.0, i as f64 + 1.0))
                .collect(),
        };
        let curves = Curves {
            title: "c".into(),
            x_label: "episode".into(),
            y_label: "return".into(),
            lines: vec![line("sac"), line("sac-ppv")],
        };
        let bars = Bars {
            title: "b".into(),
            panels: vec![(
                "f1 (bit)".into(),
                vec![Bar {
                    name: "SAC".into(),
                    key: "sac".into(),
                    mean: 3.0,
                    lo: 2.0,
                    hi: 4.0,
                }],
            )],
        };
        let sweep = Sweep {
            title: "s".into(),
            x_label: "N".into(),
            panels: vec![("f1".into(), vec![line("td3")])],
        };
        let traj = Trajectories {
            title: "t".into(),
            tracks: vec![
                track(),
                Track {
                    data: None,
                    ..track()
                },
            ],
        };
        for (name, files) in [
            ("curves", render(&dir.join("curves"), &curves).unwrap()),
            ("bars", render(&dir.join("bars"), &bars).unwrap()),
            ("sweep", render(&dir.join("sweep"), &sweep).unwrap()),
            ("traj", render(&dir.join("traj"), &traj).unwrap()),
        ] {
            let png = std::fs::read(&files[0]).unwrap();
            assert_eq!(&png[..8], b"\x89PNG\r\n\x1a\n", "{name}");
            let svg = std::fs::read_to_string(&files[1]).unwrap();
            assert!(roxmltree::Document::parse(&svg).is_ok(), "{name}");
        }
        let _ = std::fs::remove_dir_all(&dir);
    }
}
