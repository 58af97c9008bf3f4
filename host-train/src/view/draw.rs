//! A slot of one or two flights as a [`Scene`] of shapes: written as SVG
//! for the page ([`Scene::to_svg`]) and rasterised by plotters for an
//! animated GIF ([`Scene::draw`], [`gif`]), so the page and the GIF are the
//! same drawing.
//!
//! The field is drawn to scale, north up. Each BLS is a circle (class
//! `bls`) whose fill is its backlog (white empty, red full buffer) and whose
//! ring (class `share`) is its share of the deliveries so far: a full ring
//! is twice the fair share `1/N`. The coverage radius is a dashed circle
//! around the UAV (class `coverage`); the UAV (class `uav`) and its target
//! (class `target`) trail their paths (`uav-trail`, `target-trail`). The
//! slot's power links (class `power`, to every BLS in range while charging)
//! and uplink links (class `uplink`, from every BLS that delivered) join
//! them. Two flights stand side by side, and beneath them a bar per BLS
//! (class `share-diff`) shows the second's share minus the first's (a bar
//! of half the strip's height is 5 percentage points).

use std::path::Path;

use plotters::coord::Shift;
use plotters::prelude::*;

use super::{shares, Flight, ViewError};

/// An RGB colour.
pub type Rgb = (u8, u8, u8);

const INK: Rgb = (40, 40, 40);
const UAV: Rgb = (20, 90, 200);
const TARGET: Rgb = (230, 120, 0);
const POWER: Rgb = (240, 170, 30);
const UPLINK: Rgb = (30, 140, 60);
const SHARE: Rgb = (110, 60, 170);
const GRID: Rgb = (225, 225, 225);

/// One drawn element, in pixels (y down).
#[derive(Clone, Debug, PartialEq)]
pub enum Shape {
    /// A circle.
    Circle {
        /// Centre, px.
        c: (f32, f32),
        /// Radius, px.
        r: f32,
        /// Fill.
        fill: Option<Rgb>,
        /// Outline colour and width, px.
        stroke: Option<(Rgb, f32)>,
        /// Dashed outline.
        dash: bool,
        /// SVG class.
        class: &'static str,
        /// Further SVG attributes (`data-*`).
        attrs: Vec<(&'static str, String)>,
    },
    /// An open polyline.
    Path {
        /// Points, px.
        pts: Vec<(f32, f32)>,
        /// Colour and width, px.
        stroke: (Rgb, f32),
        /// Dashed.
        dash: bool,
        /// SVG class.
        class: &'static str,
        /// Further SVG attributes.
        attrs: Vec<(&'static str, String)>,
    },
    /// A rectangle.
    Rect {
        /// Top-left corner, px.
        at: (f32, f32),
        /// Width and height, px.
        size: (f32, f32),
        /// Fill.
        fill: Option<Rgb>,
        /// Outline colour and width, px.
        stroke: Option<(Rgb, f32)>,
        /// SVG class.
        class: &'static str,
        /// Further SVG attributes.
        attrs: Vec<(&'static str, String)>,
    },
    /// A line of text, its baseline starting at `at`.
    Text {
        /// Position, px.
        at: (f32, f32),
        /// Font size, px.
        size: f32,
        /// The text.
        text: String,
        /// SVG class.
        class: &'static str,
    },
}

/// A drawing: its size and shapes, back to front.
#[derive(Clone, Debug, PartialEq)]
pub struct Scene {
    /// Width, px.
    pub width: u32,
    /// Height, px.
    pub height: u32,
    /// Shapes.
    pub shapes: Vec<Shape>,
}

/// Pixels of the field's longer side.
pub const FIELD_PX: f32 = 480.0;
const MARGIN: f32 = 24.0;
const DIFF_PX: f32 = 90.0;

fn rgb(c: Rgb) -> String {
    format!("rgb({},{},{})", c.0, c.1, c.2)
}

fn esc(s: &str) -> String {
    s.replace('&', "&amp;")
        .replace('<', "&lt;")
        .replace('>', "&gt;")
        .replace('"', "&quot;")
}

/// White to red with `x` in `[0, 1]`.
fn heat(x: f32) -> Rgb {
    let x = x.clamp(0.0, 1.0);
    (
        255,
        (255.0 * (1.0 - 0.8 * x)) as u8,
        (255.0 * (1.0 - 0.85 * x)) as u8,
    )
}

/// Points of an arc around `c` from 12 o'clock clockwise over `frac` of a
/// turn.
fn arc(c: (f32, f32), r: f32, frac: f32) -> Vec<(f32, f32)> {
    let n = (48.0 * frac).ceil().max(1.0) as usize;
    (0..=n)
        .map(|i| {
            let a = std::f32::consts::TAU * frac * i as f32 / n as f32;
            (c.0 + r * a.sin(), c.1 - r * a.cos())
        })
        .collect()
}

/// A polyline of one colour and width without further attributes.
fn path(pts: Vec<(f32, f32)>, colour: Rgb, width: f32, dash: bool, class: &'static str) -> Shape {
    Shape::Path {
        pts,
        stroke: (colour, width),
        dash,
        class,
        attrs: vec![],
    }
}

/// The field of `f` after its first `k` slots (0: at the start), its
/// top-left corner at `origin`.
pub fn field(f: &Flight, k: usize, origin: (f32, f32)) -> Vec<Shape> {
    let h = &f.header;
    let scale = FIELD_PX / h.area_m[0].max(h.area_m[1]);
    let (w, ht) = (h.area_m[0] * scale, h.area_m[1] * scale);
    let px = |p: [f32; 2]| (origin.0 + p[0] * scale, origin.1 + ht - p[1] * scale);
    let k = k.min(f.slots.len());
    let slot = k.checked_sub(1).map(|i| &f.slots[i]);
    let uav = slot.map_or(h.start_m, |s| s.uav_m);
    let target = slot.map_or(h.start_m, |s| s.target_m);
    let mut out = vec![Shape::Rect {
        at: origin,
        size: (w, ht),
        fill: Some((250, 250, 247)),
        stroke: Some((INK, 1.0)),
        class: "field",
        attrs: vec![],
    }];
    // a 100 m grid
    for (axis, len) in [(0, h.area_m[0]), (1, h.area_m[1])] {
        let other = h.area_m[1 - axis];
        let mut g = 100.0;
        while g < len {
            let (mut a, mut b) = ([0.0; 2], [other; 2]);
            a[axis] = g;
            b[axis] = g;
            out.push(path(vec![px(a), px(b)], GRID, 1.0, false, "grid"));
            g += 100.0;
        }
    }
    // trails
    for (at, colour, width, dash, class) in [
        (0, UAV, 1.5, false, "uav-trail"),
        (1, TARGET, 1.0, true, "target-trail"),
    ] {
        let mut trail = vec![px(h.start_m)];
        trail.extend(f.slots[..k].iter().map(|s| px([s.uav_m, s.target_m][at])));
        out.push(path(trail, colour, width, dash, class));
    }
    // coverage around the UAV
    out.push(Shape::Circle {
        c: px(uav),
        r: h.radius_m * scale,
        fill: None,
        stroke: Some((UAV, 1.0)),
        dash: true,
        class: "coverage",
        attrs: vec![],
    });
    // the slot's links
    if let Some(s) = slot {
        if s.p_u_w > 0.0 {
            for &i in &s.charged {
                out.push(Shape::Path {
                    pts: vec![px(s.uav_m), px(h.sensors[i])],
                    stroke: (POWER, 1.5),
                    dash: true,
                    class: "power",
                    attrs: vec![("data-i", i.to_string())],
                });
            }
        }
        for &i in &s.uplink {
            out.push(Shape::Path {
                pts: vec![px(h.sensors[i]), px(s.uav_m)],
                stroke: (UPLINK, 3.0),
                dash: false,
                class: "uplink",
                attrs: vec![("data-i", i.to_string())],
            });
        }
    }
    // the BLSs: backlog fill, share ring
    let n = h.sensors.len();
    let share = slot.map_or_else(|| vec![0.0; n], |s| shares(&s.delivered_bits));
    for (i, &p) in h.sensors.iter().enumerate() {
        let backlog = slot.map_or(0.0, |s| s.backlog_bits[i]);
        let c = px(p);
        out.push(Shape::Circle {
            c,
            r: 7.0,
            fill: Some(heat(backlog / h.buffer_bits.max(1.0))),
            stroke: Some((INK, 1.0)),
            dash: false,
            class: "bls",
            attrs: vec![
                ("data-i", i.to_string()),
                ("data-x", format!("{}", p[0])),
                ("data-y", format!("{}", p[1])),
                ("data-backlog", format!("{backlog}")),
                ("data-share", format!("{}", share[i])),
            ],
        });
        let frac = (share[i] * n as f32 / 2.0).clamp(0.0, 1.0);
        if frac > 0.0 {
            out.push(Shape::Path {
                pts: arc(c, 10.5, frac),
                stroke: (SHARE, 2.5),
                dash: false,
                class: "share",
                attrs: vec![("data-i", i.to_string())],
            });
        }
    }
    // the target and the UAV
    let t = px(target);
    out.push(Shape::Path {
        pts: vec![
            (t.0 - 5.0, t.1),
            (t.0, t.1 - 5.0),
            (t.0 + 5.0, t.1),
            (t.0, t.1 + 5.0),
            (t.0 - 5.0, t.1),
        ],
        stroke: (TARGET, 2.0),
        dash: false,
        class: "target",
        attrs: vec![
            ("data-x", format!("{}", target[0])),
            ("data-y", format!("{}", target[1])),
        ],
    });
    out.push(Shape::Circle {
        c: px(uav),
        r: 6.0,
        fill: Some(UAV),
        stroke: Some(((255, 255, 255), 1.5)),
        dash: false,
        class: "uav",
        attrs: vec![
            ("data-x", format!("{}", uav[0])),
            ("data-y", format!("{}", uav[1])),
            ("data-slot", k.to_string()),
        ],
    });
    let data = slot.map_or(0.0, |s| s.data_bits);
    out.push(Shape::Text {
        at: (origin.0, origin.1 - 7.0),
        size: 13.0,
        text: format!("{}  slot {k}/{}  data {:.0} bit", h.name, h.slots, data),
        class: "caption",
    });
    out
}

/// Slot `k` of one flight, or of two side by side with the difference of
/// their shares beneath.
pub fn frame(flights: &[Flight], k: usize) -> Scene {
    let mut shapes = Vec::new();
    let mut width = MARGIN;
    let mut height: f32 = 0.0;
    for f in flights {
        let scale = FIELD_PX / f.header.area_m[0].max(f.header.area_m[1]);
        shapes.extend(field(f, k, (width, MARGIN)));
        width += f.header.area_m[0] * scale + MARGIN;
        height = height.max(MARGIN + f.header.area_m[1] * scale + MARGIN);
    }
    if let [a, b] = flights {
        let at = |f: &Flight| {
            let k = k.min(f.slots.len());
            k.checked_sub(1).map_or_else(
                || vec![0.0; f.header.sensors.len()],
                |i| shares(&f.slots[i].delivered_bits),
            )
        };
        let (sa, sb) = (at(a), at(b));
        let n = sa.len().min(sb.len()).max(1);
        let top = height;
        let mid = top + DIFF_PX / 2.0;
        let bar_w = (width - 2.0 * MARGIN) / n as f32;
        shapes.push(Shape::Text {
            at: (MARGIN, top + 2.0),
            size: 12.0,
            text: format!(
                "share of each BLS: {} minus {} (a bar of half the strip: 5 points)",
                b.header.name, a.header.name
            ),
            class: "caption",
        });
        shapes.push(path(
            vec![(MARGIN, mid), (width - MARGIN, mid)],
            INK,
            1.0,
            false,
            "axis",
        ));
        for i in 0..n {
            let d = sb[i] - sa[i];
            // 5 percentage points of share fill half the strip
            let hgt = (d / 0.05).clamp(-1.0, 1.0) * (DIFF_PX / 2.0 - 8.0);
            shapes.push(Shape::Rect {
                at: (MARGIN + i as f32 * bar_w + 1.0, mid - hgt.max(0.0)),
                size: ((bar_w - 2.0).max(1.0), hgt.abs()),
                fill: Some(if d >= 0.0 { UPLINK } else { (200, 60, 60) }),
                stroke: None,
                class: "share-diff",
                attrs: vec![("data-i", i.to_string()), ("data-diff", format!("{d}"))],
            });
        }
        height += DIFF_PX;
    }
    Scene {
        width: width.ceil() as u32,
        height: height.ceil() as u32,
        shapes,
    }
}

fn attrs_svg(attrs: &[(&'static str, String)]) -> String {
    attrs
        .iter()
        .map(|(k, v)| format!(" {k}=\"{}\"", esc(v)))
        .collect()
}

fn stroke_svg(stroke: Option<(Rgb, f32)>, dash: bool) -> String {
    match stroke {
        Some((c, w)) => format!(
            " stroke=\"{}\" stroke-width=\"{w}\"{}",
            rgb(c),
            if dash {
                " stroke-dasharray=\"4 3\""
            } else {
                ""
            }
        ),
        None => " stroke=\"none\"".into(),
    }
}

impl Scene {
    /// The scene as one `<svg>` element.
    pub fn to_svg(&self) -> String {
        use std::fmt::Write as _;
        let mut s = format!(
            "<svg xmlns=\"http://www.w3.org/2000/svg\" width=\"{w}\" height=\"{h}\" viewBox=\"0 0 {w} {h}\" font-family=\"sans-serif\">",
            w = self.width,
            h = self.height
        );
        for shape in &self.shapes {
            let _ = match shape {
                Shape::Circle { c, r, fill, stroke, dash, class, attrs } => write!(
                    s,
                    "<circle class=\"{class}\" cx=\"{:.2}\" cy=\"{:.2}\" r=\"{r:.2}\" fill=\"{}\"{}{}/>",
                    c.0,
                    c.1,
                    fill.map_or("none".into(), rgb),
                    stroke_svg(*stroke, *dash),
                    attrs_svg(attrs)
                ),
                Shape::Path { pts, stroke, dash, class, attrs } => {
                    let p: Vec<String> = pts.iter().map(|(x, y)| format!("{x:.2},{y:.2}")).collect();
                    write!(
                        s,
                        "<polyline class=\"{class}\" points=\"{}\" fill=\"none\"{}{}/>",
                        p.join(" "),
                        stroke_svg(Some(*stroke), *dash),
                        attrs_svg(attrs)
                    )
                }
                Shape::Rect { at, size, fill, stroke, class, attrs } => write!(
                    s,
                    "<rect class=\"{class}\" x=\"{:.2}\" y=\"{:.2}\" width=\"{:.2}\" height=\"{:.2}\" fill=\"{}\"{}{}/>",
                    at.0,
                    at.1,
                    size.0,
                    size.1,
                    fill.map_or("none".into(), rgb),
                    stroke_svg(*stroke, false),
                    attrs_svg(attrs)
                ),
                Shape::Text { at, size, text, class } => write!(
                    s,
                    "<text class=\"{class}\" x=\"{:.2}\" y=\"{:.2}\" font-size=\"{size}\" fill=\"{}\">{}</text>",
                    at.0,
                    at.1,
                    rgb(INK),
                    esc(text)
                ),
            };
        }
        s.push_str("</svg>");
        s
    }

    /// Draws the scene onto a plotters drawing area of its size.
    pub fn draw<DB: DrawingBackend>(&self, area: &DrawingArea<DB, Shift>) -> Result<(), String> {
        let e = |e: DrawingAreaErrorKind<DB::ErrorType>| e.to_string();
        area.fill(&WHITE).map_err(e)?;
        let col = |c: Rgb| RGBColor(c.0, c.1, c.2);
        let pt = |p: (f32, f32)| (p.0.round() as i32, p.1.round() as i32);
        for shape in &self.shapes {
            match shape {
                Shape::Circle {
                    c, r, fill, stroke, ..
                } => {
                    if let Some(f) = fill {
                        area.draw(&Circle::new(pt(*c), r.round() as i32, col(*f).filled()))
                            .map_err(e)?;
                    }
                    if let Some((s, w)) = stroke {
                        area.draw(&Circle::new(
                            pt(*c),
                            r.round() as i32,
                            col(*s).stroke_width(w.round().max(1.0) as u32),
                        ))
                        .map_err(e)?;
                    }
                }
                Shape::Path {
                    pts,
                    stroke: (s, w),
                    ..
                } => {
                    area.draw(&PathElement::new(
                        pts.iter().map(|p| pt(*p)).collect::<Vec<_>>(),
                        col(*s).stroke_width(w.round().max(1.0) as u32),
                    ))
                    .map_err(e)?;
                }
                Shape::Rect {
                    at,
                    size,
                    fill,
                    stroke,
                    ..
                } => {
                    let a = pt(*at);
                    let b = pt((at.0 + size.0, at.1 + size.1));
                    if let Some(f) = fill {
                        area.draw(&Rectangle::new([a, b], col(*f).filled()))
                            .map_err(e)?;
                    }
                    if let Some((s, w)) = stroke {
                        area.draw(&Rectangle::new(
                            [a, b],
                            col(*s).stroke_width(w.round().max(1.0) as u32),
                        ))
                        .map_err(e)?;
                    }
                }
                Shape::Text { at, size, text, .. } => {
                    let style = ("sans-serif", *size as f64).into_font().color(&col(INK));
                    let (x, y) = pt(*at);
                    // plotters places text by its top: lift it by the size
                    area.draw(&Text::new(text.clone(), (x, y - *size as i32), style))
                        .map_err(e)?;
                }
            }
        }
        Ok(())
    }
}

/// An animated GIF of `flights` (one, or two side by side), every `step`
/// slots, `delay_ms` a frame, the last frame held for two seconds (ten
/// frames at most).
pub fn gif(flights: &[Flight], path: &Path, step: usize, delay_ms: u32) -> Result<(), ViewError> {
    crate::plot::font();
    let slots = flights.iter().map(|f| f.slots.len()).max().unwrap_or(0);
    let first = frame(flights, 0);
    let gif_err = |m: String| ViewError::File {
        path: path.to_owned(),
        message: m,
    };
    let root = BitMapBackend::gif(path, (first.width, first.height), delay_ms)
        .map_err(|e| gif_err(e.to_string()))?
        .into_drawing_area();
    let step = step.max(1);
    let mut k = 0;
    loop {
        frame(flights, k).draw(&root).map_err(gif_err)?;
        root.present().map_err(|e| gif_err(e.to_string()))?;
        if k >= slots {
            break;
        }
        k = (k + step).min(slots);
    }
    // hold the end: a few more copies of the last frame
    for _ in 0..(2000 / delay_ms.max(1)).min(10) {
        frame(flights, slots).draw(&root).map_err(gif_err)?;
        root.present().map_err(|e| gif_err(e.to_string()))?;
    }
    Ok(())
}
