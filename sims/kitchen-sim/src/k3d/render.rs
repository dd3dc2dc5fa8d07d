//! A small software renderer for Kitchen3D: every collider's primitive (box, cylinder,
//! capsule) is triangulated with parry, projected through a fixed pinhole camera, flat-shaded
//! (Lambert with one directional light) and painted back to front into a plotters bitmap;
//! particles are drawn as shaded discs. No display or GPU is needed.

use std::path::Path;

use k::nalgebra as na;
use plotters::prelude::*;

use super::error::K3dError;
use super::world::{DrawClass, DrawItem};

/// A pinhole camera looking from `eye` at `target`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Camera {
    /// Eye position (m).
    pub eye: [f64; 3],
    /// Point looked at (m).
    pub target: [f64; 3],
    /// Vertical field of view (rad).
    pub fov: f64,
}

impl Default for Camera {
    /// The fixed camera of the pictures: front-left of the robot, looking at the table.
    fn default() -> Self {
        Self {
            eye: [1.9, -1.7, 1.75],
            target: [0.45, -0.1, 0.8],
            fov: 0.75,
        }
    }
}

struct View {
    r: na::Matrix3<f64>,
    eye: na::Vector3<f64>,
    f: f64,
    w: f64,
    h: f64,
}

impl View {
    fn new(c: &Camera, w: u32, h: u32) -> Self {
        let eye = na::Vector3::from(c.eye);
        let fwd = (na::Vector3::from(c.target) - eye).normalize();
        let right = fwd.cross(&na::Vector3::z()).normalize();
        let up = right.cross(&fwd);
        let r = na::Matrix3::from_rows(&[right.transpose(), up.transpose(), fwd.transpose()]);
        Self {
            r,
            eye,
            f: (h as f64 / 2.0) / (c.fov / 2.0).tan(),
            w: w as f64,
            h: h as f64,
        }
    }
    /// Pixel coordinates and depth.
    fn project(&self, p: &na::Vector3<f64>) -> (f64, f64, f64) {
        let c = self.r * (p - self.eye);
        let z = c.z.max(1e-3);
        (
            self.w / 2.0 + self.f * c.x / z,
            self.h / 2.0 - self.f * c.y / z,
            c.z,
        )
    }
}

fn base_color(class: DrawClass) -> (f64, f64, f64) {
    match class {
        DrawClass::Table => (0.72, 0.55, 0.38),
        DrawClass::Robot => (0.62, 0.64, 0.70),
        DrawClass::Particle => (0.85, 0.25, 0.2),
        DrawClass::Object(i) => [
            (0.25, 0.45, 0.85),
            (0.92, 0.92, 0.88),
            (0.3, 0.7, 0.35),
            (0.9, 0.75, 0.2),
            (0.6, 0.35, 0.75),
        ][i % 5],
    }
}

fn triangles(item: &DrawItem) -> Vec<[na::Vector3<f64>; 3]> {
    let s = item.shape.as_ref();
    let (verts, idx) = if let Some(c) = s.as_cuboid() {
        c.to_trimesh()
    } else if let Some(c) = s.as_cylinder() {
        c.to_trimesh(20)
    } else if let Some(c) = s.as_capsule() {
        c.to_trimesh(12, 6)
    } else if let Some(b) = s.as_ball() {
        b.to_trimesh(10, 6)
    } else {
        return Vec::new();
    };
    let vs: Vec<na::Vector3<f64>> = verts
        .iter()
        .map(|v| (item.pose * na::Point3::new(v.x as f64, v.y as f64, v.z as f64)).coords)
        .collect();
    idx.iter()
        .map(|t| [vs[t[0] as usize], vs[t[1] as usize], vs[t[2] as usize]])
        .collect()
}

/// Renders one frame into a `width × height` RGB buffer (row-major, 3 bytes a pixel).
pub fn render_rgb(
    items: &[DrawItem],
    cam: &Camera,
    width: u32,
    height: u32,
) -> Result<Vec<u8>, K3dError> {
    let mut buf = vec![0u8; (width * height * 3) as usize];
    {
        let root = BitMapBackend::with_buffer(&mut buf, (width, height)).into_drawing_area();
        draw(&root, items, cam, width, height)?;
        root.present()
            .map_err(|e| K3dError::Physics(format!("render: {e}")))?;
    }
    Ok(buf)
}

fn draw<DB: DrawingBackend>(
    root: &DrawingArea<DB, plotters::coord::Shift>,
    items: &[DrawItem],
    cam: &Camera,
    width: u32,
    height: u32,
) -> Result<(), K3dError> {
    let err = |e: String| K3dError::Physics(format!("render: {e}"));
    root.fill(&RGBColor(235, 238, 242))
        .map_err(|e| err(e.to_string()))?;
    let view = View::new(cam, width, height);
    let light = na::Vector3::new(0.4, -0.5, 0.8).normalize();
    enum Prim {
        Tri([(i32, i32); 3], RGBColor),
        Disc((i32, i32), i32, RGBColor),
    }
    let mut prims: Vec<(f64, Prim)> = Vec::new();
    for it in items {
        let (r, g, b) = base_color(it.class);
        if it.class == DrawClass::Particle {
            let c = it.pose.translation.vector;
            let rad = it.shape.as_ball().map(|b| b.radius as f64).unwrap_or(0.005);
            let (x, y, z) = view.project(&c);
            if z <= 0.01 {
                continue;
            }
            let pr = (view.f * rad / z).max(1.0);
            prims.push((
                z,
                Prim::Disc(
                    (x as i32, y as i32),
                    pr.round() as i32,
                    RGBColor((r * 255.0) as u8, (g * 255.0) as u8, (b * 255.0) as u8),
                ),
            ));
            continue;
        }
        for t in triangles(it) {
            let n = (t[1] - t[0]).cross(&(t[2] - t[0]));
            let nn = n.norm();
            if nn < 1e-12 {
                continue;
            }
            let n = n / nn;
            let centre = (t[0] + t[1] + t[2]) / 3.0;
            // Back-face culling (parry's meshes are wound outwards).
            if n.dot(&(view.eye - centre)) < 0.0 {
                continue;
            }
            let shade = 0.35 + 0.65 * n.dot(&light).abs();
            let p: Vec<(f64, f64, f64)> = t.iter().map(|v| view.project(v)).collect();
            if p.iter().any(|q| q.2 <= 0.01) {
                continue;
            }
            let depth = view.project(&centre).2;
            let col = RGBColor(
                (r * shade * 255.0).min(255.0) as u8,
                (g * shade * 255.0).min(255.0) as u8,
                (b * shade * 255.0).min(255.0) as u8,
            );
            prims.push((
                depth,
                Prim::Tri(
                    [
                        (p[0].0 as i32, p[0].1 as i32),
                        (p[1].0 as i32, p[1].1 as i32),
                        (p[2].0 as i32, p[2].1 as i32),
                    ],
                    col,
                ),
            ));
        }
    }
    // Painter's algorithm: far first.
    prims.sort_by(|a, b| b.0.total_cmp(&a.0));
    for (_, p) in prims {
        match p {
            Prim::Tri(v, c) => root
                .draw(&Polygon::new(v.to_vec(), c.filled()))
                .map_err(|e| err(e.to_string()))?,
            Prim::Disc(c, r, col) => root
                .draw(&Circle::new(c, r, col.filled()))
                .map_err(|e| err(e.to_string()))?,
        }
    }
    Ok(())
}

/// Renders frames side by side into one PNG (each `size × size`).
pub fn save_strip(
    frames: &[Vec<DrawItem>],
    cam: &Camera,
    size: u32,
    path: &Path,
) -> Result<(), K3dError> {
    if frames.is_empty() {
        return Err(K3dError::Physics("no frames to render".into()));
    }
    let n = frames.len() as u32;
    let root = BitMapBackend::new(path, (size * n, size)).into_drawing_area();
    let panels = root.split_evenly((1, n as usize));
    for (f, area) in frames.iter().zip(panels.iter()) {
        draw(area, f, cam, size, size)?;
    }
    root.present()
        .map_err(|e| K3dError::Physics(format!("render {}: {e}", path.display())))?;
    Ok(())
}
