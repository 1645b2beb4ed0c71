//! Pictures: film strips and animations of a replayed trial (the paper's Fig. 6–7), and
//! learning curves of a run directory (`standup plot`). SVG and PNG; every file is written to
//! a temporary file and renamed into place.
//!
//! Film strips and animations are built as a small [`Scene`] in world coordinates (metres,
//! y up), written as SVG by hand (each stick figure a `<g class="frame">`, so that tools can
//! find them) and as PNG through plotters' bitmap backend. Learning curves use plotters'
//! charts on its SVG and bitmap backends. Text uses a bundled subset of DejaVu Sans
//! (`src/fonts/`), so no system font is needed.

use crate::atomic_write::write_atomic;
use crate::replay::{Replay, ReplayTask};
use crate::results::RunRecord;
use plotters::prelude::*;
use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

/// Seconds between the frames of a film strip.
pub(crate) const FRAME_PERIOD: f64 = 0.1;
/// Seconds between the key frames of an animation.
pub(crate) const ANIMATION_PERIOD: f64 = 0.02;

/// The font family registered for plotters.
const FONT: &str = "sans-serif";

fn register_font() {
    static ONCE: std::sync::Once = std::sync::Once::new();
    ONCE.call_once(|| {
        let bytes: &'static [u8] = include_bytes!("fonts/DejaVuSans-subset.ttf");
        plotters::style::register_font(FONT, FontStyle::Normal, bytes)
            .unwrap_or_else(|_| panic!("the bundled font is a valid TrueType font"));
    });
}

/// An RGB colour.
pub(crate) type Rgb = (u8, u8, u8);

/// Colours of the sub-goals S1, S2, S3 (and more) in film strips.
pub(crate) const SUBGOAL_COLOURS: [Rgb; 4] = [
    (214, 39, 40),
    (31, 119, 180),
    (44, 160, 44),
    (148, 103, 189),
];
/// Colour of the head path.
pub(crate) const HEAD_PATH_COLOUR: Rgb = (255, 127, 14);
/// Colours of curves in learning-curve charts, in order.
pub const CURVE_COLOURS: [Rgb; 8] = [
    (31, 119, 180),
    (255, 127, 14),
    (44, 160, 44),
    (214, 39, 40),
    (148, 103, 189),
    (140, 86, 75),
    (227, 119, 194),
    (127, 127, 127),
];

/// `#RRGGBB`.
pub fn hex(c: Rgb) -> String {
    format!("#{:02X}{:02X}{:02X}", c.0, c.1, c.2)
}

/// One drawn thing, in world coordinates (m).
#[derive(Debug, Clone, PartialEq)]
pub enum Item {
    /// An open polyline; `width` in pixels.
    Line {
        points: Vec<(f64, f64)>,
        colour: Rgb,
        width: f64,
    },
    /// A filled dot; `radius` in pixels.
    Dot {
        at: (f64, f64),
        radius: f64,
        colour: Rgb,
    },
    /// Text whose baseline starts at `at`; `size` in pixels.
    Text {
        at: (f64, f64),
        text: String,
        size: f64,
        colour: Rgb,
    },
}

/// Items drawn together, with a class (`frame`, `subgoal`, `ground`, `path`, `label`) and
/// optional attributes for the SVG group.
#[derive(Debug, Clone, PartialEq)]
pub struct Group {
    pub class: &'static str,
    pub attrs: Vec<(&'static str, String)>,
    pub items: Vec<Item>,
}

/// Most pixels of a PNG picture: 5·10^7 (150 MB of RGB).
pub(crate) const MAX_PIXELS: u64 = 50_000_000;

/// A picture in world coordinates.
#[derive(Debug, Clone, PartialEq)]
pub struct Scene {
    pub groups: Vec<Group>,
    /// (x_min, y_min, x_max, y_max), m.
    pub bounds: (f64, f64, f64, f64),
    /// Pixels per metre.
    pub scale: f64,
}

impl Scene {
    /// Image size in pixels.
    pub fn size(&self) -> (u32, u32) {
        let (x0, y0, x1, y1) = self.bounds;
        (
            ((x1 - x0) * self.scale).ceil().max(1.0) as u32,
            ((y1 - y0) * self.scale).ceil().max(1.0) as u32,
        )
    }

    fn px(&self, p: (f64, f64)) -> (f64, f64) {
        let (x0, _, _, y1) = self.bounds;
        ((p.0 - x0) * self.scale, (y1 - p.1) * self.scale)
    }

    /// The scene as an SVG document.
    pub fn to_svg(&self) -> String {
        let (w, h) = self.size();
        let mut s = String::new();
        let _ = writeln!(
            s,
            r#"<svg xmlns="http://www.w3.org/2000/svg" width="{w}" height="{h}" viewBox="0 0 {w} {h}">"#
        );
        let _ = writeln!(s, r#"<rect width="{w}" height="{h}" fill="white"/>"#);
        for g in &self.groups {
            let _ = write!(s, r#"<g class="{}""#, g.class);
            for (k, v) in &g.attrs {
                let _ = write!(s, r#" {k}="{}""#, xml_escape(v));
            }
            s.push_str(">\n");
            for it in &g.items {
                self.item_svg(&mut s, it);
            }
            s.push_str("</g>\n");
        }
        s.push_str("</svg>\n");
        s
    }

    fn item_svg(&self, s: &mut String, it: &Item) {
        match it {
            Item::Line {
                points,
                colour,
                width,
            } => {
                let pts = self.points_attr(points);
                let _ = writeln!(
                    s,
                    r#"<polyline points="{pts}" fill="none" stroke="{}" stroke-width="{width}" stroke-linejoin="round" stroke-linecap="round"/>"#,
                    hex(*colour)
                );
            }
            Item::Dot { at, radius, colour } => {
                let (x, y) = self.px(*at);
                let _ = writeln!(
                    s,
                    r#"<circle cx="{x:.1}" cy="{y:.1}" r="{radius}" fill="{}"/>"#,
                    hex(*colour)
                );
            }
            Item::Text {
                at,
                text,
                size,
                colour,
            } => {
                let (x, y) = self.px(*at);
                let _ = writeln!(
                    s,
                    r#"<text x="{x:.1}" y="{y:.1}" font-family="DejaVu Sans, sans-serif" font-size="{size}" fill="{}">{}</text>"#,
                    hex(*colour),
                    xml_escape(text)
                );
            }
        }
    }

    fn points_attr(&self, points: &[(f64, f64)]) -> String {
        let mut out = String::new();
        for (i, p) in points.iter().enumerate() {
            let (x, y) = self.px(*p);
            if i > 0 {
                out.push(' ');
            }
            let _ = write!(out, "{x:.1},{y:.1}");
        }
        out
    }

    /// The scene as PNG bytes (RGB, 8 bits); a picture of more than `MAX_PIXELS` is refused
    /// (its buffer alone would take gigabytes).
    pub fn to_png(&self) -> crate::Result<Vec<u8>> {
        register_font();
        let (w, h) = self.size();
        if w as u64 * h as u64 > MAX_PIXELS {
            return Err(crate::Error::bad(format!(
                "the picture would be {w} × {h} pixels, more than {MAX_PIXELS}; choose a \
                 smaller --spacing"
            )));
        }
        let mut buf = vec![255u8; w as usize * h as usize * 3];
        {
            let root = BitMapBackend::with_buffer(&mut buf, (w, h)).into_drawing_area();
            let err = |e: String| crate::Error::Other(anyhow::anyhow!("drawing the PNG: {e}"));
            let ip = |p: (f64, f64)| {
                let (x, y) = self.px(p);
                (x.round() as i32, y.round() as i32)
            };
            for g in &self.groups {
                for it in &g.items {
                    match it {
                        Item::Line {
                            points,
                            colour,
                            width,
                        } => {
                            let style = RGBColor(colour.0, colour.1, colour.2)
                                .stroke_width(width.round().max(1.0) as u32);
                            root.draw(&PathElement::new(
                                points.iter().map(|p| ip(*p)).collect::<Vec<_>>(),
                                style,
                            ))
                            .map_err(|e| err(e.to_string()))?;
                        }
                        Item::Dot { at, radius, colour } => {
                            root.draw(&Circle::new(
                                ip(*at),
                                radius.round().max(1.0) as i32,
                                RGBColor(colour.0, colour.1, colour.2).filled(),
                            ))
                            .map_err(|e| err(e.to_string()))?;
                        }
                        Item::Text {
                            at,
                            text,
                            size,
                            colour,
                        } => {
                            let (x, y) = ip(*at);
                            let style = (FONT, *size)
                                .into_font()
                                .color(&RGBColor(colour.0, colour.1, colour.2));
                            // plotters places text by its top-left corner; the scene by baseline.
                            root.draw(&plotters::element::Text::new(
                                text.clone(),
                                (x, y - (0.8 * size) as i32),
                                style,
                            ))
                            .map_err(|e| err(e.to_string()))?;
                        }
                    }
                }
            }
            root.present().map_err(|e| err(e.to_string()))?;
        }
        encode_png(&buf, w, h)
    }
}

/// RGB8 pixels as PNG bytes.
pub(crate) fn encode_png(rgb: &[u8], w: u32, h: u32) -> crate::Result<Vec<u8>> {
    let mut out = Vec::new();
    {
        let mut enc = png::Encoder::new(&mut out, w, h);
        enc.set_color(png::ColorType::Rgb);
        enc.set_depth(png::BitDepth::Eight);
        let mut wr = enc
            .write_header()
            .map_err(|e| anyhow::anyhow!("PNG encoding: {e}"))?;
        wr.write_image_data(rgb)
            .map_err(|e| anyhow::anyhow!("PNG encoding: {e}"))?;
    }
    Ok(out)
}

fn xml_escape(s: &str) -> String {
    s.replace('&', "&amp;")
        .replace('<', "&lt;")
        .replace('>', "&gt;")
        .replace('"', "&quot;")
}

/// Grey of frame i of n: light early, dark late.
fn frame_grey(i: usize, n: usize) -> Rgb {
    let f = if n <= 1 {
        1.0
    } else {
        i as f64 / (n - 1) as f64
    };
    let g = (200.0 * (1.0 - f)).round() as u8;
    (g, g, g)
}

/// Film strip steps: every [`FRAME_PERIOD`] and the last step.
pub(crate) fn strip_steps(r: &Replay) -> Vec<usize> {
    let every = ((FRAME_PERIOD / r.dt).round() as usize).max(1);
    let last = r.frames.len().saturating_sub(1);
    let mut v: Vec<usize> = (0..=last).step_by(every).collect();
    if v.last() != Some(&last) {
        v.push(last);
    }
    v
}

/// The stick figure of a robot state, shifted by `dx`: foot (heel–toe), shank, thigh, trunk,
/// and a head dot.
fn robot_items(pts: &[[f32; 2]; 6], dx: f64, colour: Rgb, width: f64) -> Vec<Item> {
    let p = |i: usize| (pts[i][0] as f64 + dx, pts[i][1] as f64);
    vec![
        Item::Line {
            points: vec![p(0), p(1)],
            colour,
            width,
        },
        Item::Line {
            points: vec![p(2), p(3), p(4), p(5)],
            colour,
            width,
        },
        Item::Dot {
            at: p(5),
            radius: width + 1.5,
            colour,
        },
    ]
}

/// A posture (θ1, θ2, θp) as link points, the foot centre at (x, 0) and flat.
fn posture_points(pl: &crate::robot::Plant, posture: [f32; 3], x: f32) -> [[f32; 2]; 6] {
    let st = crate::robot::batch::RobotState::at_pose(posture[0], posture[1], posture[2], x, 0.0);
    crate::robot::batch::link_points(pl, &st)
}

/// The film strip of a replay (the paper's Fig. 7): a stick figure every 0.1 s, shifted right
/// by `spacing` m per frame, later frames darker, the ground line and the head's path. For
/// hierarchical runs the sub-goal postures are drawn at the left (as in Fig. 6), and the state
/// at which each is reached is drawn in its colour with its time. The pendulum: rods about
/// one pivot, later darker, and the path of the bob.
pub fn film_strip(r: &Replay, spacing: f64) -> Scene {
    match (&r.task, r.task.plant()) {
        (ReplayTask::Pendulum(p), _) => pendulum_strip(r, p.length as f64),
        (_, Some(pl)) => robot_strip(r, pl, spacing),
        (_, None) => unreachable!("robot tasks have a plant"),
    }
}

/// The extent of a film strip's figures: x from `x_min` to `x_max`, y up to `y_max` (m).
struct Extent {
    x_min: f64,
    x_max: f64,
    y_max: f64,
}

impl Extent {
    /// Nothing yet, and at least 1.6 m high.
    fn new() -> Extent {
        Extent {
            x_min: f64::INFINITY,
            x_max: f64::NEG_INFINITY,
            y_max: 1.6,
        }
    }

    /// Take in a figure's points shifted right by `dx`.
    fn figure(&mut self, pts: &[[f32; 2]; 6], dx: f64) {
        for p in pts {
            self.x_min = self.x_min.min(p[0] as f64 + dx);
            self.x_max = self.x_max.max(p[0] as f64 + dx);
            self.y_max = self.y_max.max(p[1] as f64);
        }
    }

    /// Take in a point.
    fn point(&mut self, (x, y): (f64, f64)) {
        self.x_min = self.x_min.min(x);
        self.x_max = self.x_max.max(x);
        self.y_max = self.y_max.max(y);
    }
}

/// The robot's link points at frame `k` of a replay.
fn frame_points(r: &Replay, pl: &crate::robot::Plant, k: usize) -> [[f32; 2]; 6] {
    crate::robot::batch::link_points(pl, &r.frames[k].robot().expect("robot task"))
}

fn robot_strip(r: &Replay, pl: &crate::robot::Plant, spacing: f64) -> Scene {
    let per_step = spacing / (FRAME_PERIOD / r.dt);
    let mut ext = Extent::new();
    let mut groups = Vec::new();
    let subgoals = r.task.subgoals();
    if !subgoals.is_empty() {
        groups.push(subgoal_group(r, pl, &subgoals, &mut ext));
    }
    let head: Vec<(f64, f64)> = (0..r.frames.len())
        .map(|k| {
            let pts = frame_points(r, pl, k);
            (pts[5][0] as f64 + k as f64 * per_step, pts[5][1] as f64)
        })
        .collect();
    groups.extend(frame_groups(r, pl, per_step, &mut ext));
    groups.extend(reached_groups(r, pl, per_step, &mut ext));
    for &p in &head {
        ext.point(p);
    }
    groups.push(Group {
        class: "path",
        attrs: vec![],
        items: vec![Item::Line {
            points: head,
            colour: HEAD_PATH_COLOUR,
            width: 1.0,
        }],
    });
    let (x0, x1) = (ext.x_min - 0.3, ext.x_max + 0.3);
    groups.insert(0, ground_group(x0, x1));
    groups.push(robot_label(r, (x0 + 0.05, ext.y_max + 0.25)));
    Scene {
        groups,
        bounds: (x0, -0.3, x1, ext.y_max + 0.45),
        scale: 100.0,
    }
}

/// The sub-goal postures at the left of a strip (Fig. 6): the initial state, then S1, S2, ...
fn subgoal_group(
    r: &Replay,
    pl: &crate::robot::Plant,
    subgoals: &[[f32; 3]],
    ext: &mut Extent,
) -> Group {
    // Room at the left for the postures.
    let x0 = -(0.9 * (subgoals.len() + 1) as f64 + 0.6);
    let first = r.frames[0].robot().expect("robot task");
    let start = crate::robot::batch::link_points(pl, &first);
    let shift = x0 - first.q[0] as f64;
    let mut items = robot_items(&start, shift, (0, 0, 0), 2.0);
    items.push(Item::Text {
        at: (x0 - 0.25, -0.15),
        text: "x(0)".into(),
        size: 13.0,
        colour: (0, 0, 0),
    });
    ext.figure(&start, shift);
    for (k, g) in subgoals.iter().enumerate() {
        let x = x0 + 0.9 * (k + 1) as f64;
        let pts = posture_points(pl, *g, x as f32);
        ext.figure(&pts, 0.0);
        let c = SUBGOAL_COLOURS[k % SUBGOAL_COLOURS.len()];
        items.extend(robot_items(&pts, 0.0, c, 2.0));
        items.push(Item::Text {
            at: (x - 0.1, -0.15),
            text: format!("S{}", k + 1),
            size: 13.0,
            colour: c,
        });
    }
    Group {
        class: "subgoals",
        attrs: vec![],
        items,
    }
}

/// A stick figure every [`FRAME_PERIOD`] s and at the end, shifted right by `per_step` m per
/// control step, later frames darker.
fn frame_groups(
    r: &Replay,
    pl: &crate::robot::Plant,
    per_step: f64,
    ext: &mut Extent,
) -> Vec<Group> {
    let steps = strip_steps(r);
    let n = steps.len();
    let mut groups = Vec::with_capacity(n);
    for (i, &k) in steps.iter().enumerate() {
        let pts = frame_points(r, pl, k);
        let dx = k as f64 * per_step;
        ext.figure(&pts, dx);
        groups.push(Group {
            class: "frame",
            attrs: vec![("data-t", format!("{:.2}", r.frames[k].t))],
            items: robot_items(&pts, dx, frame_grey(i, n), 1.5),
        });
    }
    groups
}

/// The states at which sub-goals were reached, in their colours, with their times.
fn reached_groups(
    r: &Replay,
    pl: &crate::robot::Plant,
    per_step: f64,
    ext: &mut Extent,
) -> Vec<Group> {
    let mut groups = Vec::new();
    for (j, &s) in r.evaluation.subtask_steps.iter().enumerate() {
        let k = s as usize;
        if k >= r.frames.len() {
            continue;
        }
        let t = r.frames[k].t;
        let pts = frame_points(r, pl, k);
        let dx = k as f64 * per_step;
        let c = SUBGOAL_COLOURS[j % SUBGOAL_COLOURS.len()];
        let mut items = robot_items(&pts, dx, c, 2.5);
        items.push(Item::Text {
            at: (pts[5][0] as f64 + dx - 0.2, pts[5][1] as f64 + 0.12),
            text: format!("S{} {:.2} s", j + 1, t),
            size: 12.0,
            colour: c,
        });
        ext.y_max = ext.y_max.max(pts[5][1] as f64 + 0.2);
        groups.push(Group {
            class: "reached",
            attrs: vec![
                ("data-subgoal", format!("{}", j + 1)),
                ("data-t", format!("{:.2}", t)),
            ],
            items,
        });
    }
    groups
}

/// The ground line from `x0` to `x1`.
fn ground_group(x0: f64, x1: f64) -> Group {
    Group {
        class: "ground",
        attrs: vec![],
        items: vec![Item::Line {
            points: vec![(x0, 0.0), (x1, 0.0)],
            colour: (90, 90, 90),
            width: 1.0,
        }],
    }
}

/// A robot strip's caption at `at`: the run, whether it stood up, how the trial ended and when.
fn robot_label(r: &Replay, at: (f64, f64)) -> Group {
    let e = &r.evaluation;
    let outcome = if e.success {
        "stood up"
    } else {
        "did not stand up"
    };
    let end = match e.end {
        crate::evaluate::EvalEnd::Failed => "fell",
        crate::evaluate::EvalEnd::Timeout => "time up",
        crate::evaluate::EvalEnd::Diverged => "diverged",
    };
    Group {
        class: "label",
        attrs: vec![],
        items: vec![Item::Text {
            at,
            text: format!(
                "{}: {outcome} ({end} at {:.2} s), frames every {FRAME_PERIOD} s",
                r.header.run_id, e.seconds
            ),
            size: 14.0,
            colour: (0, 0, 0),
        }],
    }
}

fn pendulum_strip(r: &Replay, length: f64) -> Scene {
    let steps = strip_steps(r);
    let bob = |f: &crate::evaluate::Frame| {
        let th = f.plant[0] as f64;
        (length * th.sin(), length * th.cos())
    };
    let mut groups = Vec::new();
    let n = steps.len();
    for (i, &k) in steps.iter().enumerate() {
        let f = &r.frames[k];
        let b = bob(f);
        let c = frame_grey(i, n);
        groups.push(Group {
            class: "frame",
            attrs: vec![("data-t", format!("{:.2}", f.t))],
            items: vec![
                Item::Line {
                    points: vec![(0.0, 0.0), b],
                    colour: c,
                    width: 1.5,
                },
                Item::Dot {
                    at: b,
                    radius: 3.0,
                    colour: c,
                },
            ],
        });
    }
    groups.push(Group {
        class: "path",
        attrs: vec![],
        items: vec![Item::Line {
            points: r.frames.iter().map(bob).collect(),
            colour: HEAD_PATH_COLOUR,
            width: 1.0,
        }],
    });
    let m = 1.3 * length;
    groups.push(Group {
        class: "label",
        attrs: vec![],
        items: vec![Item::Text {
            at: (-m + 0.05, m - 0.1),
            text: format!(
                "{}: {}, {:.2} s",
                r.header.run_id,
                if r.evaluation.success {
                    "swung up and held"
                } else {
                    "did not succeed"
                },
                r.evaluation.seconds
            ),
            size: 12.0,
            colour: (0, 0, 0),
        }],
    });
    Scene {
        groups,
        bounds: (-m, -m, m, m),
        scale: 160.0,
    }
}

/// An animated SVG (SMIL) of the replay: one stick figure (or pendulum) moving in real time,
/// key frames every `ANIMATION_PERIOD` s, repeating; the ground line and the head path
/// stay.
pub fn animation_svg(r: &Replay) -> String {
    let every = ((ANIMATION_PERIOD / r.dt).round() as usize).max(1);
    let last = r.frames.len().saturating_sub(1);
    let mut keys: Vec<usize> = (0..=last).step_by(every).collect();
    if keys.last() != Some(&last) {
        keys.push(last);
    }
    let duration = r.frames[last].t.max(r.dt);
    // Static parts and bounds from a strip with no shift.
    let base = match (&r.task, r.task.plant()) {
        (ReplayTask::Pendulum(p), _) => pendulum_strip(r, p.length as f64),
        (_, Some(pl)) => robot_strip(r, pl, 0.0),
        _ => unreachable!("robot tasks have a plant"),
    };
    let scene = Scene {
        groups: base
            .groups
            .iter()
            .filter(|g| g.class != "frame" && g.class != "reached")
            .cloned()
            .collect(),
        ..base.clone()
    };
    // Polylines of the figure per key frame: (body, foot) for the robot, rod for the pendulum.
    let lines: Vec<Vec<Vec<(f64, f64)>>> = keys
        .iter()
        .map(|&k| {
            let f = &r.frames[k];
            match r.task.plant() {
                Some(pl) => {
                    let pts = crate::robot::batch::link_points(pl, &f.robot().expect("robot"));
                    let p = |i: usize| (pts[i][0] as f64, pts[i][1] as f64);
                    vec![vec![p(2), p(3), p(4), p(5)], vec![p(0), p(1)]]
                }
                None => {
                    let l = match &r.task {
                        ReplayTask::Pendulum(p) => p.length as f64,
                        _ => 1.0,
                    };
                    let th = f.plant[0] as f64;
                    vec![vec![(0.0, 0.0), (l * th.sin(), l * th.cos())]]
                }
            }
        })
        .collect();
    let mut svg = scene.to_svg();
    let end = svg.rfind("</svg>").expect("an svg document");
    svg.truncate(end);
    let key_times: Vec<String> = keys
        .iter()
        .map(|&k| format!("{:.4}", (r.frames[k].t / duration).min(1.0)))
        .collect();
    let _ = writeln!(
        svg,
        r#"<g class="figure" data-frames="{}" data-duration="{duration:.2}">"#,
        keys.len()
    );
    for part in 0..lines[0].len() {
        let values: Vec<String> = lines.iter().map(|l| scene.points_attr(&l[part])).collect();
        let _ = writeln!(
            svg,
            r#"<polyline points="{}" fill="none" stroke="black" stroke-width="2.5" stroke-linejoin="round"><animate attributeName="points" dur="{duration:.3}s" repeatCount="indefinite" calcMode="linear" keyTimes="{}" values="{}"/></polyline>"#,
            values[0],
            key_times.join(";"),
            values.join(";")
        );
    }
    svg.push_str("</g>\n</svg>\n");
    svg
}

/// Replay run `run_id` of `run_dir` and write its pictures into `out_dir`:
/// `RUN_ID-strip.svg`, `RUN_ID-strip.png`, `RUN_ID-motion.svg` (animated) and
/// `RUN_ID-trajectory.csv`. Returns the paths written.
pub fn write_run_pictures(
    run_dir: &Path,
    run_id: &str,
    out_dir: &Path,
) -> crate::Result<Vec<PathBuf>> {
    let r = crate::replay::replay(run_dir, run_id)?;
    std::fs::create_dir_all(out_dir)
        .map_err(|e| crate::Error::bad(format!("{}: {e}", out_dir.display())))?;
    let strip = film_strip(&r, DEFAULT_SPACING);
    let paths: Vec<PathBuf> = ["strip.svg", "strip.png", "motion.svg", "trajectory.csv"]
        .iter()
        .map(|s| out_dir.join(format!("{run_id}-{s}")))
        .collect();
    write_atomic(&paths[0], strip.to_svg())?;
    write_atomic(&paths[1], &strip.to_png()?)?;
    write_atomic(&paths[2], animation_svg(&r))?;
    write_atomic(&paths[3], crate::replay::trajectory_csv(&r))?;
    Ok(paths)
}

/// Default film-strip shift per frame (m).
pub const DEFAULT_SPACING: f64 = 0.15;

// ---------------------------------------------------------------------------------------
// Learning curves.

/// One trial's line of `trials.jsonl`.
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct TrialPoint {
    /// 0-based trial index.
    pub trial: u32,
    /// Trial length (s).
    pub seconds: f64,
    /// The trial's return ∫ r dt = Σ r_k Δt (absent from logs written before it was recorded).
    pub ret: Option<f64>,
    /// Whether the trial was a success.
    pub success: bool,
    /// Units per network, where the log has them.
    pub units: BTreeMap<String, u32>,
    /// Robot tasks: the trial's highest head (m) and longest hold at standing height (s).
    pub peak_head: Option<f64>,
    pub hold_seconds: Option<f64>,
}

/// Per run id, its trials in order, from `DIR/trials.jsonl` (written by `train --log-trials`).
/// A torn last line is skipped; any other bad line is an error naming it.
pub(crate) fn read_trials(
    path: &Path,
    dt_of: &BTreeMap<String, f64>,
) -> crate::Result<BTreeMap<String, Vec<TrialPoint>>> {
    let text = std::fs::read_to_string(path).map_err(|e| {
        crate::Error::bad(format!(
            "{}: cannot read ({e}); train with --log-trials to write it",
            path.display()
        ))
    })?;
    let lines: Vec<&str> = text.lines().filter(|l| !l.trim().is_empty()).collect();
    let mut out: BTreeMap<String, Vec<TrialPoint>> = BTreeMap::new();
    let mut last_steps: BTreeMap<String, u64> = BTreeMap::new();
    for (i, line) in lines.iter().enumerate() {
        let v: serde_json::Value = match serde_json::from_str(line) {
            Ok(v) => v,
            Err(_) if i + 1 == lines.len() && !text.ends_with('\n') => {
                eprintln!(
                    "standup: {}: the last line is incomplete (its writer stopped mid-line); it \
                     is left out",
                    path.display()
                );
                break;
            }
            Err(e) => {
                return Err(crate::Error::bad(format!(
                    "{}: line {}: {e}",
                    path.display(),
                    i + 1
                )))
            }
        };
        let id = v["run_id"].as_str().unwrap_or_default().to_string();
        let ev = &v["event"];
        if ev["event"] != "trial_ended" {
            continue;
        }
        let bad = |what: &str| {
            crate::Error::bad(format!(
                "{}: line {}: trial_ended without `{what}`",
                path.display(),
                i + 1
            ))
        };
        let trial = ev["trial"].as_u64().ok_or_else(|| bad("trial"))? as u32;
        let steps = ev["steps"].as_u64().ok_or_else(|| bad("steps"))?;
        let prev = last_steps.insert(id.clone(), steps).unwrap_or(0);
        let dt = dt_of.get(&id).copied().unwrap_or(0.01);
        let units = v["units"]
            .as_object()
            .map(|m| {
                m.iter()
                    .filter_map(|(k, n)| n.as_u64().map(|n| (k.clone(), n as u32)))
                    .collect()
            })
            .unwrap_or_default();
        out.entry(id).or_default().push(TrialPoint {
            trial,
            seconds: steps.saturating_sub(prev) as f64 * dt,
            ret: ev["return"].as_f64(),
            success: ev["success"].as_bool().unwrap_or(false),
            units,
            peak_head: v["peak_head"].as_f64(),
            hold_seconds: v["hold_seconds"].as_f64(),
        });
    }
    Ok(out)
}

/// Per trial index t: (t + 1, q25, median, q75) of `value` over the runs that have trial t.
pub(crate) fn quartiles_by_trial(
    runs: &BTreeMap<String, Vec<TrialPoint>>,
    value: impl Fn(&TrialPoint) -> Option<f64>,
) -> Vec<(f64, f64, f64, f64)> {
    let n = runs.values().map(|v| v.len()).max().unwrap_or(0);
    let mut out = Vec::new();
    for t in 0..n {
        let mut vals: Vec<f64> = runs
            .values()
            .filter_map(|v| v.get(t).and_then(&value))
            .filter(|x| x.is_finite())
            .collect();
        if vals.is_empty() {
            continue;
        }
        vals.sort_by(f64::total_cmp);
        out.push((
            (t + 1) as f64,
            crate::report::quantile(&vals, 0.25),
            crate::report::quantile(&vals, 0.5),
            crate::report::quantile(&vals, 0.75),
        ));
    }
    out
}

/// A chart: title, axis labels, and series of (x, y) points, optionally with a band.
#[derive(Debug, Clone)]
pub struct Chart {
    pub title: String,
    pub x_label: String,
    pub y_label: String,
    /// (name, colour, points, band (x, low, high)).
    pub series: Vec<Series>,
}

/// One curve of a chart.
#[derive(Debug, Clone)]
pub struct Series {
    pub name: String,
    pub colour: Rgb,
    pub points: Vec<(f64, f64)>,
    /// An interquartile band: (x, low, high).
    pub band: Vec<(f64, f64, f64)>,
}

/// Chart size in pixels.
pub const CHART_SIZE: (u32, u32) = (800, 480);

fn draw_chart<DB: DrawingBackend>(
    area: DrawingArea<DB, plotters::coord::Shift>,
    c: &Chart,
) -> crate::Result<()> {
    let err = |e: String| crate::Error::Other(anyhow::anyhow!("drawing {}: {e}", c.title));
    area.fill(&WHITE).map_err(|e| err(e.to_string()))?;
    let all = c
        .series
        .iter()
        .flat_map(|s| {
            s.points
                .iter()
                .copied()
                .chain(s.band.iter().flat_map(|b| [(b.0, b.1), (b.0, b.2)]))
        })
        .filter(|p| p.0.is_finite() && p.1.is_finite());
    let (mut x0, mut x1, mut y0, mut y1) = (
        f64::INFINITY,
        f64::NEG_INFINITY,
        f64::INFINITY,
        f64::NEG_INFINITY,
    );
    for (x, y) in all {
        x0 = x0.min(x);
        x1 = x1.max(x);
        y0 = y0.min(y);
        y1 = y1.max(y);
    }
    if !x0.is_finite() {
        (x0, x1, y0, y1) = (0.0, 1.0, 0.0, 1.0);
    }
    if x1 <= x0 {
        x1 = x0 + 1.0;
    }
    if y1 <= y0 {
        y1 = y0 + 1.0;
    }
    let pad = 0.05 * (y1 - y0);
    register_font();
    let mut chart = ChartBuilder::on(&area)
        .caption(&c.title, (FONT, 20))
        .margin(12)
        .x_label_area_size(40)
        .y_label_area_size(60)
        .build_cartesian_2d(x0..x1, (y0 - pad)..(y1 + pad))
        .map_err(|e| err(e.to_string()))?;
    chart
        .configure_mesh()
        .x_desc(&c.x_label)
        .y_desc(&c.y_label)
        .label_style((FONT, 13))
        .light_line_style(RGBColor(235, 235, 235))
        .draw()
        .map_err(|e| err(e.to_string()))?;
    for s in &c.series {
        let col = RGBColor(s.colour.0, s.colour.1, s.colour.2);
        if !s.band.is_empty() {
            let poly: Vec<(f64, f64)> = s
                .band
                .iter()
                .map(|b| (b.0, b.2))
                .chain(s.band.iter().rev().map(|b| (b.0, b.1)))
                .collect();
            chart
                .draw_series(std::iter::once(Polygon::new(poly, col.mix(0.25).filled())))
                .map_err(|e| err(e.to_string()))?;
        }
        chart
            .draw_series(LineSeries::new(
                s.points.iter().copied(),
                col.stroke_width(2),
            ))
            .map_err(|e| err(e.to_string()))?
            .label(&s.name)
            .legend(move |(x, y)| Rectangle::new([(x, y - 4), (x + 16, y + 4)], col.filled()));
    }
    chart
        .configure_series_labels()
        .label_font((FONT, 13))
        .background_style(WHITE.mix(0.8))
        .border_style(RGBColor(180, 180, 180))
        .draw()
        .map_err(|e| err(e.to_string()))?;
    area.present().map_err(|e| err(e.to_string()))?;
    Ok(())
}

impl Chart {
    /// As SVG.
    pub(crate) fn to_svg(&self) -> crate::Result<String> {
        let mut s = String::new();
        {
            let area = SVGBackend::with_string(&mut s, CHART_SIZE).into_drawing_area();
            draw_chart(area, self)?;
        }
        Ok(s)
    }

    /// As PNG bytes.
    pub(crate) fn to_png(&self) -> crate::Result<Vec<u8>> {
        let (w, h) = CHART_SIZE;
        let mut buf = vec![255u8; w as usize * h as usize * 3];
        {
            let area = BitMapBackend::with_buffer(&mut buf, (w, h)).into_drawing_area();
            draw_chart(area, self)?;
        }
        encode_png(&buf, w, h)
    }
}

/// The learning curves of a run directory: (file stem, chart). From `runs.jsonl` alone:
/// `success` (the fraction of all runs with a successful trial by each trial, the paper's
/// count) and `learned` (the fraction of runs that had learned by each trial, and the mean
/// share of evaluation starts that stood). From `trials.jsonl` too (`train --log-trials`),
/// where it exists: `return` (the return ∫ r dt per trial, median and interquartile band
/// over runs), `success_rate` (the share of runs whose trial t succeeded, in windows of
/// trials: the per-trial learning curve), `head` and `hold` (robot tasks), and `units`. From
/// `trace.csv` (`train --trace`): the per-step charts of [`trace_charts`].
pub fn learning_charts(run_dir: &Path) -> crate::Result<Vec<(String, Chart)>> {
    let records = crate::results::read_records(&run_dir.join("runs.jsonl"))?;
    if records.is_empty() {
        return Err(crate::Error::bad(format!(
            "{}: no runs.jsonl records to plot",
            run_dir.display()
        )));
    }
    let mut charts = vec![success_chart(&records), learned_chart(&records)];
    let log = run_dir.join("trials.jsonl");
    if log.exists() {
        charts.extend(trial_charts(&records, &log)?);
    }
    let trace = run_dir.join("trace.csv");
    if trace.exists() {
        charts.extend(trace_charts(&trace)?);
    }
    Ok(charts)
}

/// The charts that need a trial log.
fn trial_charts(records: &[RunRecord], log: &Path) -> crate::Result<Vec<(String, Chart)>> {
    let dt_of: BTreeMap<String, f64> = records
        .iter()
        .map(|r| {
            let dt = r.params["learner"]["dt"].as_f64().unwrap_or(0.01);
            (r.run_id.clone(), dt)
        })
        .collect();
    let trials = read_trials(log, &dt_of)?;
    let mut charts = Vec::new();
    let has_return = trials.values().flatten().any(|t| t.ret.is_some());
    let stem = "return";
    let label = if has_return {
        "return Σ r Δt"
    } else {
        "trial length (s) (the log holds no returns)"
    };
    let value = |t: &TrialPoint| if has_return { t.ret } else { Some(t.seconds) };
    // A per-trial quantity as its median and IQR over the runs.
    let per_trial =
        |stem: &str, what: &str, y_label: &str, value: &dyn Fn(&TrialPoint) -> Option<f64>| {
            let q = quartiles_by_trial(&trials, value);
            (
                stem.to_string(),
                Chart {
                    title: format!(
                        "{}: {what}per trial, median and IQR over {} runs",
                        task_of(records),
                        trials.len()
                    ),
                    x_label: "trial".into(),
                    y_label: y_label.into(),
                    series: vec![Series {
                        name: "median".into(),
                        colour: CURVE_COLOURS[0],
                        points: q.iter().map(|p| (p.0, p.2)).collect(),
                        band: q.iter().map(|p| (p.0, p.1, p.3)).collect(),
                    }],
                },
            )
        };
    charts.push(per_trial(stem, "", label, &value));
    charts.push(success_rate_chart(records, &trials));
    // How near the trials came to standing (robot tasks).
    if trials.values().flatten().any(|t| t.peak_head.is_some()) {
        for (stem, what, y, f) in [
            (
                "head",
                "highest head ",
                "peak head height (m)",
                (|t: &TrialPoint| t.peak_head) as fn(&TrialPoint) -> Option<f64>,
            ),
            (
                "hold",
                "longest hold at standing height ",
                "hold (s)",
                |t: &TrialPoint| t.hold_seconds,
            ),
        ] {
            charts.push(per_trial(stem, what, y, &f));
        }
    }
    let mut names: Vec<String> = trials
        .values()
        .flatten()
        .flat_map(|t| t.units.keys().cloned())
        .collect();
    names.sort();
    names.dedup();
    let series = names
        .iter()
        .enumerate()
        .map(|(i, n)| {
            let q = quartiles_by_trial(&trials, |t| t.units.get(n).map(|&u| u as f64));
            Series {
                name: n.clone(),
                colour: CURVE_COLOURS[i % CURVE_COLOURS.len()],
                points: q.iter().map(|p| (p.0, p.2)).collect(),
                band: vec![],
            }
        })
        .collect();
    charts.push((
        "units".into(),
        Chart {
            title: format!("{}: units per network (median over runs)", task_of(records)),
            x_label: "trial".into(),
            y_label: "units".into(),
            series,
        },
    ));
    Ok(charts)
}

/// Most trials one trace chart draws (evenly spread over those traced).
const CHART_TRIALS: usize = 6;

/// The charts of `trace.csv` (`train --trace`, [`learning_charts`]): for each traced run (file
/// stem `trace-SEED-WHAT`), V, δ, σ, the actor's output before noise and its step against
/// time in the trial, one curve per traced trial; and the units of each network against the
/// trial.
fn trace_charts(path: &Path) -> crate::Result<Vec<(String, Chart)>> {
    let text = std::fs::read_to_string(path).map_err(|e| crate::Error::io(path, e))?;
    let mut lines = text.lines();
    let header: Vec<&str> = lines.next().unwrap_or("").split(',').collect();
    let col = |name: &str| header.iter().position(|h| *h == name);
    let (Some(seed_c), Some(trial_c), Some(t_c)) = (col("seed"), col("trial"), col("t")) else {
        return Err(crate::Error::bad(format!(
            "{}: not a trace (no seed, trial and t columns)",
            path.display()
        )));
    };
    // (seed, trial) → rows of numbers (a torn last line is skipped).
    let mut runs: std::collections::BTreeMap<u32, std::collections::BTreeMap<u32, Vec<Vec<f64>>>> =
        Default::default();
    for line in lines {
        let f: Vec<&str> = line.split(',').collect();
        if f.len() != header.len() {
            continue;
        }
        let (Ok(seed), Ok(trial)) = (f[seed_c].parse::<u32>(), f[trial_c].parse::<u32>()) else {
            continue;
        };
        let row = f
            .iter()
            .map(|v| v.parse::<f64>().unwrap_or(f64::NAN))
            .collect();
        runs.entry(seed)
            .or_default()
            .entry(trial)
            .or_default()
            .push(row);
    }
    let actions: Vec<usize> = (1..).map_while(|j| col(&format!("a{j}"))).collect();
    let unit_cols: Vec<(String, usize)> = header
        .iter()
        .enumerate()
        .filter_map(|(i, h)| h.strip_prefix("units_").map(|n| (n.to_string(), i)))
        .collect();
    let mut out = Vec::new();
    for (seed, trials) in &runs {
        let keys: Vec<u32> = trials.keys().copied().collect();
        let shown: Vec<u32> = if keys.len() <= CHART_TRIALS {
            keys.clone()
        } else {
            (0..CHART_TRIALS)
                .map(|i| keys[i * (keys.len() - 1) / (CHART_TRIALS - 1)])
                .collect()
        };
        let per_trial = |c: usize| -> Vec<Series> {
            shown
                .iter()
                .enumerate()
                .map(|(i, t)| Series {
                    name: format!("trial {t}"),
                    colour: CURVE_COLOURS[i % CURVE_COLOURS.len()],
                    points: trials[t].iter().map(|r| (r[t_c], r[c])).collect(),
                    band: vec![],
                })
                .collect()
        };
        let mut add = |what: &str, title: &str, y: &str, series: Vec<Series>| {
            out.push((
                format!("trace-{seed}-{what}"),
                Chart {
                    title: format!("seed {seed}: {title}"),
                    x_label: "t in the trial (s)".into(),
                    y_label: y.into(),
                    series,
                },
            ));
        };
        for (what, name, title, y) in [
            ("value", "v", "the critic's value V(x)", "V"),
            ("delta", "delta", "the TD error δ", "δ"),
            ("sigma", "sigma", "the exploration amplitude σ", "σ"),
            (
                "actor-step",
                "actor_step",
                "the actor's step η_A Δt |δ_A| ‖n‖",
                "step",
            ),
        ] {
            if let Some(c) = col(name) {
                add(what, title, y, per_trial(c));
            }
        }
        for (j, &c) in actions.iter().enumerate() {
            let title = format!("actor output {} before noise and squash", j + 1);
            add(&format!("a{}", j + 1), &title, "A", per_trial(c));
        }
        // Units per network at the end of each traced trial.
        let series = unit_cols
            .iter()
            .enumerate()
            .map(|(i, (name, c))| Series {
                name: name.clone(),
                colour: CURVE_COLOURS[i % CURVE_COLOURS.len()],
                points: trials
                    .iter()
                    .filter_map(|(t, rows)| rows.last().map(|r| (*t as f64, r[*c])))
                    .collect(),
                band: vec![],
            })
            .collect();
        out.push((
            format!("trace-{seed}-units"),
            Chart {
                title: format!("seed {seed}: units per network at each traced trial's end"),
                x_label: "trial".into(),
                y_label: "units".into(),
                series,
            },
        ));
    }
    Ok(out)
}

/// Trials per window of the per-trial success rate.
pub(crate) const RATE_WINDOW: u32 = 10;

/// The per-trial success rate: per window of [`RATE_WINDOW`] trials, the share of the trials
/// run in it (by every run still learning) that succeeded.
fn success_rate_chart(
    records: &[RunRecord],
    trials: &BTreeMap<String, Vec<TrialPoint>>,
) -> (String, Chart) {
    let mut bins: BTreeMap<u32, (u32, u32)> = BTreeMap::new();
    for t in trials.values().flatten() {
        let b = bins.entry(t.trial / RATE_WINDOW).or_default();
        b.0 += t.success as u32;
        b.1 += 1;
    }
    let points = bins
        .iter()
        .map(|(b, (k, n))| {
            (
                ((b * RATE_WINDOW) as f64 + RATE_WINDOW as f64 / 2.0),
                *k as f64 / (*n).max(1) as f64,
            )
        })
        .collect();
    (
        "success_rate".into(),
        Chart {
            title: format!(
                "{}: successful trials per trial run (windows of {RATE_WINDOW} trials, {} runs)",
                task_of(records),
                trials.len()
            ),
            x_label: "trial".into(),
            y_label: "share of trials that succeeded".into(),
            series: vec![Series {
                name: "with exploration".into(),
                colour: CURVE_COLOURS[0],
                points,
                band: vec![],
            }],
        },
    )
}

/// A step curve through (trial, fraction) points, from (0, 0) to the budget.
fn step_points(curve: &[(u32, f64)], budget: u32) -> Vec<(f64, f64)> {
    let mut pts = vec![(0.0, 0.0)];
    for (t, f) in curve {
        let last = pts.last().map(|p| p.1).unwrap_or(0.0);
        pts.push((*t as f64, last));
        pts.push((*t as f64, *f));
    }
    let end = pts.last().map(|p| p.1).unwrap_or(0.0);
    pts.push((budget as f64, end));
    pts
}

/// The fraction of runs with a successful trial by each trial (the paper's count).
fn success_chart(records: &[RunRecord]) -> (String, Chart) {
    let curve = crate::report::success_curve(records.iter());
    let budget = records.iter().map(|r| r.trials).max().unwrap_or(1);
    (
        "success".into(),
        Chart {
            title: format!(
                "{}: runs with a successful trial, by trial ({} runs)",
                task_of(records),
                records.len()
            ),
            x_label: "trial".into(),
            y_label: "fraction of runs".into(),
            series: vec![Series {
                name: "a successful trial".into(),
                colour: CURVE_COLOURS[0],
                points: step_points(&curve, budget),
                band: vec![],
            }],
        },
    )
}

/// The fraction of evaluated runs that had learned by each trial, and the mean share of
/// evaluation starts that stood at each evaluation trial (an evaluation cut short after a
/// failure from x(0) counts its untried starts as not standing).
fn learned_chart(records: &[RunRecord]) -> (String, Chart) {
    let evaluated: Vec<&RunRecord> = records.iter().filter(|r| r.learned.is_some()).collect();
    let n = evaluated.len().max(1) as f64;
    let mut t: Vec<u32> = evaluated
        .iter()
        .filter_map(|r| r.trials_to_learned)
        .collect();
    t.sort_unstable();
    let mut curve: Vec<(u32, f64)> = Vec::new();
    for (i, &s) in t.iter().enumerate() {
        let f = (i + 1) as f64 / n;
        match curve.last_mut() {
            Some(last) if last.0 == s => last.1 = f,
            _ => curve.push((s, f)),
        }
    }
    let budget = records.iter().map(|r| r.trials).max().unwrap_or(1);
    let mut stands: BTreeMap<u32, (f64, u32)> = BTreeMap::new();
    for r in &evaluated {
        let starts = r.params["schedule"]["eval_starts"].as_u64().unwrap_or(0) as f64 + 1.0;
        for e in &r.evaluations {
            let s = stands.entry(e[0]).or_default();
            s.0 += e[1] as f64 / starts;
            s.1 += 1;
        }
    }
    (
        "learned".into(),
        Chart {
            title: format!(
                "{}: greedy evaluations ({} of {} runs evaluated)",
                task_of(records),
                evaluated.len(),
                records.len()
            ),
            x_label: "trial".into(),
            y_label: "fraction".into(),
            series: vec![
                Series {
                    name: "runs learned".into(),
                    colour: CURVE_COLOURS[0],
                    points: step_points(&curve, budget),
                    band: vec![],
                },
                Series {
                    name: "starts that stood (mean)".into(),
                    colour: CURVE_COLOURS[1 % CURVE_COLOURS.len()],
                    points: stands
                        .iter()
                        .map(|(t, (sum, k))| (*t as f64, sum / (*k).max(1) as f64))
                        .collect(),
                    band: vec![],
                },
            ],
        },
    )
}

fn task_of(records: &[RunRecord]) -> String {
    let mut t: Vec<&str> = records.iter().map(|r| r.task.as_str()).collect();
    t.sort();
    t.dedup();
    t.join(", ")
}

/// Write the learning curves of `run_dir` into `out_dir` as `NAME.svg` and `NAME.png`
/// (`return`, `success`, `units`). Returns the paths written.
pub fn write_learning_curves(run_dir: &Path, out_dir: &Path) -> crate::Result<Vec<PathBuf>> {
    let charts = learning_charts(run_dir)?;
    std::fs::create_dir_all(out_dir)
        .map_err(|e| crate::Error::bad(format!("{}: {e}", out_dir.display())))?;
    let mut out = Vec::new();
    for (stem, c) in &charts {
        let svg = out_dir.join(format!("{stem}.svg"));
        write_atomic(&svg, &c.to_svg()?)?;
        let png = out_dir.join(format!("{stem}.png"));
        write_atomic(&png, &c.to_png()?)?;
        out.extend([svg, png]);
    }
    Ok(out)
}
