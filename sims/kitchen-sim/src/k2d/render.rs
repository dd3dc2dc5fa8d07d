//! Pictures of Kitchen2D runs with plotters: a PNG strip of frames side by side, or an
//! animated GIF.
//!
//! Particles are coloured by where they are: inside a cup or the spoon's bowl in their
//! liquid's colour, anywhere else (spilled on the table, still falling) in red. A failed pour
//! therefore shows red particles beside the target cup, a failed scoop a half-empty bowl.

use plotters::coord::Shift;
use plotters::prelude::*;

use super::consts::*;
use super::error::K2dError;
use super::geometry::{Part, Pose};
use super::objects::ObjectKind;
use super::world::{Liquid, Snapshot, World};

/// What a drawn body is (sets its colour and how particles are counted against it).
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Role {
    /// A kitchen object.
    Object(ObjectKind),
    /// The pushed disc of the top-down push world.
    Disc,
    /// The pusher of the top-down push world.
    Pusher,
}

/// A body to draw: its parts in its own frame; its pose comes from each snapshot.
#[derive(Debug, Clone, PartialEq)]
pub struct Drawable {
    /// Name (for captions).
    pub name: String,
    /// Kind.
    pub role: Role,
    /// Convex parts in the body frame.
    pub parts: Vec<Part>,
}

/// The static description of a scene: everything a snapshot does not carry.
#[derive(Debug, Clone, PartialEq)]
pub struct SceneInfo {
    /// Static geometry in world coordinates (table, walls, faucet).
    pub env: Vec<Part>,
    /// Moving bodies, in the order of [`Snapshot::objects`].
    pub bodies: Vec<Drawable>,
    /// Whether to draw the gripper.
    pub show_gripper: bool,
    /// A goal position to mark (push), drawn with its success disc of radius 2.
    pub goal: Option<[f64; 2]>,
    /// Liquid of each particle.
    pub liquids: Vec<Liquid>,
    /// Fixed view `(x_min, x_max, y_min, y_max)`; `None` fits the view to the bodies and the
    /// gripper over all frames.
    pub view: Option<(f64, f64, f64, f64)>,
}

impl SceneInfo {
    /// The description of a kitchen world (the view is fitted to the frames when drawing).
    pub fn of_world(w: &World) -> Self {
        Self {
            env: w.env_parts.clone(),
            bodies: w
                .objects()
                .iter()
                .map(|o| Drawable {
                    name: o.name.clone(),
                    role: Role::Object(o.kind),
                    parts: o.parts.clone(),
                })
                .collect(),
            show_gripper: true,
            goal: None,
            liquids: w.particles().iter().map(|p| p.liquid).collect(),
            view: None,
        }
    }
}

fn pad_view(v: (f64, f64, f64, f64), pad: f64) -> (f64, f64, f64, f64) {
    let v = (
        v.0.max(WORLD_X.0) - pad,
        v.1.min(WORLD_X.1) + pad,
        v.2.max(WORLD_Y.0) - pad / 2.0,
        v.3.min(WORLD_Y.1) + pad,
    );
    // Keep a 4:3 aspect so strips of different scenes look alike.
    let (w, h) = (v.1 - v.0, v.3 - v.2);
    if w / h > 4.0 / 3.0 {
        let extra = w * 0.75 - h;
        (v.0, v.1, v.2, v.3 + extra)
    } else {
        let extra = h * 4.0 / 3.0 - w;
        (v.0 - extra / 2.0, v.1 + extra / 2.0, v.2, v.3)
    }
}

fn outline_points(p: &Part, pose: &Pose) -> Vec<[f64; 2]> {
    match p.outline() {
        Ok(vs) => vs.iter().map(|v| pose.apply(*v)).collect(),
        Err((c, r)) => {
            let c = pose.apply(c);
            vec![[c[0] - r, c[1] - r], [c[0] + r, c[1] + r]]
        }
    }
}

/// Picture options.
#[derive(Debug, Clone, PartialEq)]
pub struct RenderOptions {
    /// Pixel width of one frame (height follows the view's aspect).
    pub frame_width: u32,
    /// Frames in a PNG strip (taken evenly from the recording, always including the last).
    pub strip_frames: usize,
    /// Lines of text written in a band under the frames.
    pub caption: Vec<String>,
    /// View override `(x_min, x_max, y_min, y_max)`.
    pub view: Option<(f64, f64, f64, f64)>,
    /// GIF frame delay in milliseconds.
    pub gif_delay_ms: u32,
}

impl Default for RenderOptions {
    fn default() -> Self {
        Self {
            frame_width: 320,
            strip_frames: 4,
            caption: Vec::new(),
            view: None,
            gif_delay_ms: 80,
        }
    }
}

fn rgb(c: (u8, u8, u8)) -> RGBColor {
    RGBColor(c.0, c.1, c.2)
}

fn body_color(role: &Role) -> RGBColor {
    rgb(match role {
        Role::Object(ObjectKind::Cup(_)) => (15, 0, 100),
        Role::Object(ObjectKind::Spoon(_)) => (90, 90, 120),
        Role::Object(ObjectKind::Stirrer(_)) => (120, 170, 190),
        Role::Object(ObjectKind::Block(_)) => (0, 120, 0),
        Role::Disc => (100, 160, 200),
        Role::Pusher => (174, 136, 218),
    })
}

fn liquid_color(l: Liquid) -> RGBColor {
    rgb(match l {
        Liquid::Water => (26, 130, 252),
        Liquid::Coffee => (140, 70, 20),
        Liquid::Cream => (200, 180, 120),
        Liquid::Sugar => (240, 120, 170),
    })
}

const SPILLED: RGBColor = RGBColor(220, 30, 30);

/// Whether a particle at `q` is inside some cup or bowl of the snapshot.
fn contained(scene: &SceneInfo, snap: &Snapshot, q: [f64; 2]) -> bool {
    scene.bodies.iter().zip(&snap.objects).any(|(b, pose)| {
        let local = pose.apply_inverse(q);
        match b.role {
            Role::Object(ObjectKind::Cup(c)) => c.contains_local(local),
            Role::Object(ObjectKind::Spoon(s)) => s.in_bowl_local(local),
            _ => false,
        }
    })
}

/// Indices of the particles of `snap` that are in no cup and no spoon bowl (spilled or still
/// falling): the ones drawn red.
pub fn spilled_particles(scene: &SceneInfo, snap: &Snapshot) -> Vec<usize> {
    snap.particles
        .iter()
        .enumerate()
        .filter(|(_, q)| !contained(scene, snap, [q[0] as f64, q[1] as f64]))
        .map(|(i, _)| i)
        .collect()
}

struct Frame<'a, 'b> {
    view: (f64, f64, f64, f64),
    scale: f64,
    height_px: f64,
    area: &'a DrawingArea<BitMapBackend<'b>, Shift>,
}

impl Frame<'_, '_> {
    fn px(&self, p: [f64; 2]) -> (i32, i32) {
        (
            ((p[0] - self.view.0) * self.scale).round() as i32,
            (self.height_px - (p[1] - self.view.2) * self.scale).round() as i32,
        )
    }

    fn part(&self, part: &Part, pose: &Pose, color: RGBColor) {
        match part.outline() {
            Ok(vs) => {
                let pts: Vec<(i32, i32)> = vs.iter().map(|v| self.px(pose.apply(*v))).collect();
                let _ = self.area.draw(&Polygon::new(pts, color.filled()));
            }
            Err((c, r)) => {
                let c = self.px(pose.apply(c));
                let rad = (r * self.scale).round().max(1.0) as i32;
                let _ = self.area.draw(&Circle::new(c, rad, color.filled()));
            }
        }
    }
}

fn draw_frame(
    area: &DrawingArea<BitMapBackend<'_>, Shift>,
    scene: &SceneInfo,
    snap: &Snapshot,
    view: (f64, f64, f64, f64),
) -> Result<(), K2dError> {
    area.fill(&WHITE)
        .map_err(|e| K2dError::Render(e.to_string()))?;
    let (w, h) = area.dim_in_pixel();
    let scale = w as f64 / (view.1 - view.0);
    let f = Frame {
        view,
        scale,
        height_px: h as f64,
        area,
    };
    for p in &scene.env {
        f.part(p, &Pose::default(), RGBColor(70, 70, 70));
    }
    if let Some(g) = scene.goal {
        let c = f.px(g);
        let rad = (2.0 * scale).round() as i32;
        let _ = area.draw(&Circle::new(c, rad, RGBColor(0, 160, 0).stroke_width(2)));
        let _ = area.draw(&Circle::new(c, 4, RGBColor(0, 160, 0).filled()));
    }
    for (b, pose) in scene.bodies.iter().zip(&snap.objects) {
        let color = body_color(&b.role);
        for p in &b.parts {
            f.part(p, pose, color);
        }
    }
    if scene.show_gripper {
        let g = snap.gripper;
        for (side, off) in snap.finger_offsets.iter().enumerate() {
            let x = off + FINGER_WIDTH / 2.0;
            let c = if side == 0 { [-x, 0.0] } else { [x, 0.0] };
            let finger = Part::Box {
                center: c,
                half: [FINGER_WIDTH / 2.0, FINGER_HEIGHT / 2.0],
            };
            f.part(&finger, &g, RGBColor(244, 170, 66));
        }
    }
    let prad = (PARTICLE_RADIUS * scale).round().max(1.0) as i32;
    for (i, q) in snap.particles.iter().enumerate() {
        let q = [q[0] as f64, q[1] as f64];
        let color = if contained(scene, snap, q) {
            liquid_color(scene.liquids.get(i).copied().unwrap_or(Liquid::Water))
        } else {
            SPILLED
        };
        let _ = area.draw(&Circle::new(f.px(q), prad, color.filled()));
    }
    let time = format!("t = {:.1} s", snap.step as f64 * DT);
    draw_lines(area, &[time]);
    Ok(())
}

/// Pixel height of one caption line.
const LINE: u32 = 16;

/// Draws text lines from the top-left corner. Text needs a system font; on a machine without
/// one the picture is still written, without the words.
fn draw_lines(area: &DrawingArea<BitMapBackend<'_>, Shift>, lines: &[String]) {
    for (k, line) in lines.iter().enumerate() {
        let _ = area.draw(&Text::new(
            line.clone(),
            (6, 3 + (LINE as i32) * k as i32),
            ("sans-serif", 13).into_font().color(&BLACK),
        ));
    }
}

/// Splits off a white caption band under the frames and writes the caption there.
fn with_caption<'a>(
    root: DrawingArea<BitMapBackend<'a>, Shift>,
    frame_height: u32,
    caption: &[String],
) -> Result<DrawingArea<BitMapBackend<'a>, Shift>, K2dError> {
    root.fill(&WHITE)
        .map_err(|e| K2dError::Render(e.to_string()))?;
    if caption.is_empty() {
        return Ok(root);
    }
    let (top, band) = root.split_vertically(frame_height);
    draw_lines(&band, caption);
    Ok(top)
}

fn band_height(caption: &[String]) -> u32 {
    if caption.is_empty() {
        0
    } else {
        LINE * caption.len() as u32 + 6
    }
}

/// The view: the override, the scene's fixed view, or the box around every body and the
/// gripper over all frames (particles left out: spilled ones may have fallen far).
fn frame_view(
    scene: &SceneInfo,
    frames: &[Snapshot],
    opts: &RenderOptions,
) -> (f64, f64, f64, f64) {
    if let Some(v) = opts.view.or(scene.view) {
        return v;
    }
    let mut lo = [f64::INFINITY; 2];
    let mut hi = [f64::NEG_INFINITY; 2];
    let mut grow = |p: [f64; 2]| {
        lo = [lo[0].min(p[0]), lo[1].min(p[1])];
        hi = [hi[0].max(p[0]), hi[1].max(p[1])];
    };
    for snap in frames {
        for (b, pose) in scene.bodies.iter().zip(&snap.objects) {
            for p in &b.parts {
                outline_points(p, pose).into_iter().for_each(&mut grow);
            }
        }
        if scene.show_gripper {
            let g = snap.gripper;
            grow([g.x - 3.5, g.y - 1.5]);
            grow([g.x + 3.5, g.y + 1.5]);
        }
    }
    if !lo[0].is_finite() {
        return (WORLD_X.0, WORLD_X.1, WORLD_Y.0, WORLD_Y.1);
    }
    pad_view((lo[0], hi[0], lo[1].min(-0.5), hi[1]), 2.0)
}

fn frame_size(view: (f64, f64, f64, f64), width: u32) -> (u32, u32) {
    let h = (width as f64 * (view.3 - view.2) / (view.1 - view.0)).round() as u32;
    (width.max(16), h.max(16))
}

/// Picks `n` frames evenly, always including the first and the last.
fn pick_frames(frames: &[Snapshot], n: usize) -> Vec<&Snapshot> {
    if frames.len() <= n || n < 2 {
        return frames.iter().collect();
    }
    (0..n)
        .map(|k| &frames[k * (frames.len() - 1) / (n - 1)])
        .collect()
}

/// Draws `opts.strip_frames` frames side by side into a PNG, the caption underneath.
pub fn render_png_strip(
    scene: &SceneInfo,
    frames: &[Snapshot],
    path: &std::path::Path,
    opts: &RenderOptions,
) -> Result<(), K2dError> {
    if frames.is_empty() {
        return Err(K2dError::Render("no frames were recorded".into()));
    }
    let view = frame_view(scene, frames, opts);
    let (fw, fh) = frame_size(view, opts.frame_width);
    let picked = pick_frames(frames, opts.strip_frames.max(1));
    let band = band_height(&opts.caption);
    let root = BitMapBackend::new(path, (fw * picked.len() as u32, fh + band)).into_drawing_area();
    let top = with_caption(root.clone(), fh, &opts.caption)?;
    let panels = top.split_evenly((1, picked.len()));
    for (panel, snap) in panels.iter().zip(&picked) {
        draw_frame(panel, scene, snap, view)?;
    }
    root.present().map_err(|e| K2dError::Render(e.to_string()))
}

/// Writes all frames as an animated GIF, the caption under every frame.
pub fn render_gif(
    scene: &SceneInfo,
    frames: &[Snapshot],
    path: &std::path::Path,
    opts: &RenderOptions,
) -> Result<(), K2dError> {
    if frames.is_empty() {
        return Err(K2dError::Render("no frames were recorded".into()));
    }
    let view = frame_view(scene, frames, opts);
    let (fw, fh) = frame_size(view, opts.frame_width);
    let band = band_height(&opts.caption);
    let root = BitMapBackend::gif(path, (fw, fh + band), opts.gif_delay_ms)
        .map_err(|e| K2dError::Render(e.to_string()))?
        .into_drawing_area();
    for snap in frames {
        let top = with_caption(root.clone(), fh, &opts.caption)?;
        draw_frame(&top, scene, snap, view)?;
        root.present()
            .map_err(|e| K2dError::Render(e.to_string()))?;
    }
    Ok(())
}
