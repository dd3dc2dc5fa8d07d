//! `cargo xtask pr2-urdf`: derive the project's own PR2 model from the reference facts.
//!
//! ```text
//! cargo xtask pr2-urdf --reference <folder> --out sims/kitchen-sim/data/pr2/pr2.urdf
//! ```
//!
//! The reference folder (Willow Garage's `pr2_description`, as edited for Drake: a
//! `urdf/pr2_simplified.urdf` and its `meshes/`) is not part of the repository; only the derived
//! model is shipped, so this tool runs only when the model is regenerated. It is read with
//! `urdf-rs`. The tool keeps the links on the kinematic chains that matter for
//! Kitchen3D (thesis ch. 3, §3.4.2): planar base (x, y, theta), torso lift, head pan/tilt, two
//! 7-DOF arms down to the gripper palm and tool frame. Joint origins, axes, limits and link
//! masses are copied unchanged. Every collision mesh is replaced by boxes fitted to the
//! link's *solid* (the low-poly `*_L.obj` is used where it exists): the mesh is voxelised on
//! 1 cm cells (cells whose centres are inside by the even-odd rule along vertical lines, plus
//! surface samples at most 5 mm apart), the bounding box of those points is split in two
//! along the axis and coordinate that minimise the summed volume whenever that saves at least
//! 20 %, up to three levels (at most eight boxes a link; boxes under 0.5 L are kept whole).
//! Fitting the solid rather than the vertices keeps hollow shells (the base, the torso) from
//! being split into face plates with gaps between them. The four
//! revolute finger joints of the reference become one parallel gripper per hand: two
//! prismatic fingers that open symmetrically along the palm's y axis, sized from the finger
//! and finger-tip meshes, with the opening range (0 to 0.09 m between the pads) of the
//! reference's `*_gripper_joint`. Sensor frames, casters and cameras are dropped.

use std::collections::{BTreeMap, BTreeSet};
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use anyhow::{bail, Context, Result};
use clap::Args;

/// Arguments of `cargo xtask pr2-urdf`.
#[derive(Args, Debug)]
pub struct Pr2UrdfArgs {
    /// Folder of the reference data (holds `urdf/pr2_simplified.urdf` and `meshes/`); not
    /// shipped with the project, so it has no default.
    #[arg(long)]
    pub reference: PathBuf,
    /// Where to write the derived model.
    #[arg(long, default_value = "sims/kitchen-sim/data/pr2/pr2.urdf")]
    pub out: PathBuf,
}

/// The links whose ancestors (and themselves) are kept.
const TERMINALS: [&str; 5] = [
    "head_tilt_link",
    "r_gripper_palm_link",
    "r_gripper_tool_frame",
    "l_gripper_palm_link",
    "l_gripper_tool_frame",
];

/// Total opening between the finger pads of the reference's (commented) `*_gripper_joint`.
const GRIPPER_MAX_OPENING: f64 = 0.09;

/// An axis-aligned box in some frame.
#[derive(Debug, Clone, Copy)]
struct Aabb {
    lo: [f64; 3],
    hi: [f64; 3],
}

impl Aabb {
    fn empty() -> Self {
        Self {
            lo: [f64::INFINITY; 3],
            hi: [f64::NEG_INFINITY; 3],
        }
    }
    fn add(&mut self, p: [f64; 3]) {
        for ((lo, hi), v) in self.lo.iter_mut().zip(&mut self.hi).zip(p) {
            *lo = lo.min(v);
            *hi = hi.max(v);
        }
    }
    fn union(&mut self, o: &Aabb) {
        self.add(o.lo);
        self.add(o.hi);
    }
    fn center(&self) -> [f64; 3] {
        [0, 1, 2].map(|i| 0.5 * (self.lo[i] + self.hi[i]))
    }
    fn size(&self) -> [f64; 3] {
        [0, 1, 2].map(|i| (self.hi[i] - self.lo[i]).max(0.005))
    }
}

/// Rotation matrix of URDF roll-pitch-yaw (fixed axes x, y, z: R = Rz(y) Ry(p) Rx(r)).
fn rpy_matrix(rpy: [f64; 3]) -> [[f64; 3]; 3] {
    let (sr, cr) = rpy[0].sin_cos();
    let (sp, cp) = rpy[1].sin_cos();
    let (sy, cy) = rpy[2].sin_cos();
    [
        [cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
        [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
        [-sp, cp * sr, cp * cr],
    ]
}

fn transform(origin: &urdf_rs::Pose, p: [f64; 3]) -> [f64; 3] {
    let r = rpy_matrix([origin.rpy[0], origin.rpy[1], origin.rpy[2]]);
    [0, 1, 2].map(|i| origin.xyz[i] + r[i][0] * p[0] + r[i][1] * p[1] + r[i][2] * p[2])
}

/// Vertices of an OBJ mesh after `origin` and `scale`.
fn mesh_points(path: &Path, origin: &urdf_rs::Pose, scale: [f64; 3]) -> Result<Vec<[f64; 3]>> {
    let text = std::fs::read_to_string(path)
        .with_context(|| format!("reading mesh {}", path.display()))?;
    let mut pts = Vec::new();
    for line in text.lines() {
        let mut it = line.split_whitespace();
        if it.next() != Some("v") {
            continue;
        }
        let v: Vec<f64> = it
            .take(3)
            .map(|s| s.parse::<f64>())
            .collect::<Result<_, _>>()
            .with_context(|| format!("bad vertex line {line:?} in {}", path.display()))?;
        if v.len() != 3 {
            bail!(
                "vertex line {line:?} in {} has {} coordinates",
                path.display(),
                v.len()
            );
        }
        pts.push(transform(
            origin,
            [v[0] * scale[0], v[1] * scale[1], v[2] * scale[2]],
        ));
    }
    if pts.is_empty() {
        bail!("mesh {} has no vertices", path.display());
    }
    Ok(pts)
}

fn aabb_of(pts: &[[f64; 3]]) -> Aabb {
    let mut b = Aabb::empty();
    for p in pts {
        b.add(*p);
    }
    b
}

fn volume(b: &Aabb) -> f64 {
    b.size().iter().product()
}

/// A box is split when its two halves' summed volume is below this fraction of its own.
const SPLIT_RATIO: f64 = 0.8;
/// Boxes smaller than this (m³) are not split.
const MIN_SPLIT_VOLUME: f64 = 5e-4;
/// Levels of splitting (at most `2^SPLIT_DEPTH` boxes a link).
const SPLIT_DEPTH: usize = 3;

/// Boxes fitted to a vertex set: one AABB, split in two along the axis and coordinate that
/// minimise the summed volume when that saves more than `1 − SPLIT_RATIO` of it (recursively,
/// `depth` times; boxes under `MIN_SPLIT_VOLUME` are kept whole).
fn fit_boxes(pts: &[[f64; 3]], depth: usize) -> Vec<Aabb> {
    let whole = aabb_of(pts);
    if depth == 0 || pts.len() < 8 || volume(&whole) < MIN_SPLIT_VOLUME {
        return vec![whole];
    }
    let mut best: Option<(f64, usize, f64)> = None;
    for axis in 0..3 {
        let mut sorted = pts.to_vec();
        sorted.sort_by(|a, b| a[axis].total_cmp(&b[axis]));
        let n = sorted.len();
        // Prefix and suffix boxes.
        let mut pre = Vec::with_capacity(n);
        let mut b = Aabb::empty();
        for p in &sorted {
            b.add(*p);
            pre.push(b);
        }
        let mut suf = vec![Aabb::empty(); n];
        let mut b = Aabb::empty();
        for i in (0..n).rev() {
            b.add(sorted[i]);
            suf[i] = b;
        }
        for i in 3..n.saturating_sub(3) {
            if sorted[i][axis] == sorted[i - 1][axis] {
                continue;
            }
            let v = volume(&pre[i - 1]) + volume(&suf[i]);
            if best.is_none_or(|(bv, _, _)| v < bv) {
                best = Some((v, axis, 0.5 * (sorted[i - 1][axis] + sorted[i][axis])));
            }
        }
    }
    match best {
        Some((v, axis, cut)) if v < SPLIT_RATIO * volume(&whole) => {
            let (lo, hi): (Vec<[f64; 3]>, Vec<[f64; 3]>) = pts.iter().partition(|p| p[axis] < cut);
            let mut out = fit_boxes(&lo, depth - 1);
            out.extend(fit_boxes(&hi, depth - 1));
            out
        }
        _ => vec![whole],
    }
}

/// The collision mesh of a link resolved against the reference folder (low-poly if present).
fn resolve_mesh(urdf_dir: &Path, filename: &str) -> PathBuf {
    let p = urdf_dir.join(filename);
    let low = p.with_file_name(format!(
        "{}_L.obj",
        p.file_stem().and_then(|s| s.to_str()).unwrap_or_default()
    ));
    if low.exists() {
        low
    } else {
        p
    }
}

/// Vertices of all mesh collisions of `link` in the link frame (empty: the link has none).
fn link_points(urdf_dir: &Path, link: &urdf_rs::Link) -> Result<Vec<[f64; 3]>> {
    let mut pts = Vec::new();
    for c in &link.collision {
        if let urdf_rs::Geometry::Mesh { filename, scale } = &c.geometry {
            let s = scale.map(|s| [s[0], s[1], s[2]]).unwrap_or([1.0; 3]);
            pts.extend(mesh_points(
                &resolve_mesh(urdf_dir, filename),
                &c.origin,
                s,
            )?);
        }
    }
    Ok(pts)
}

/// Edge of the voxels the link solids are sampled on (m).
const VOXEL: f64 = 0.01;

/// Vertices and triangles of an OBJ mesh after `origin` and `scale` (polygons fanned).
fn mesh_triangles(
    path: &Path,
    origin: &urdf_rs::Pose,
    scale: [f64; 3],
) -> Result<Vec<[[f64; 3]; 3]>> {
    let pts = mesh_points(path, origin, scale)?;
    let text = std::fs::read_to_string(path)
        .with_context(|| format!("reading mesh {}", path.display()))?;
    let mut tris = Vec::new();
    for line in text.lines() {
        let mut it = line.split_whitespace();
        if it.next() != Some("f") {
            continue;
        }
        let idx: Vec<usize> = it
            .map(|tok| {
                let i: i64 = tok
                    .split('/')
                    .next()
                    .unwrap_or_default()
                    .parse()
                    .with_context(|| format!("bad face {line:?} in {}", path.display()))?;
                let k = if i < 0 { pts.len() as i64 + i } else { i - 1 };
                if k < 0 || k as usize >= pts.len() {
                    bail!(
                        "face {line:?} in {} indexes past the vertices",
                        path.display()
                    );
                }
                Ok(k as usize)
            })
            .collect::<Result<_>>()?;
        for w in 1..idx.len().saturating_sub(1) {
            tris.push([pts[idx[0]], pts[idx[w]], pts[idx[w + 1]]]);
        }
    }
    Ok(tris)
}

/// Samples of the solid bounded by `tris`: points on the surface (at most half a cell apart,
/// in units of 0.1 mm) and the voxel cells (edge [`VOXEL`]) whose centres lie inside: along
/// every vertical line through a cell centre, those between successive crossings of the
/// surface (even-odd rule; a line with an odd number of crossings is filled from its lowest
/// to its highest crossing).
fn voxelize(
    tris: &[[[f64; 3]; 3]],
    cells: &mut BTreeSet<[i64; 3]>,
    surface: &mut BTreeSet<[i64; 3]>,
) {
    let h = VOXEL;
    let mut columns: BTreeMap<[i64; 2], Vec<f64>> = BTreeMap::new();
    for t in tris {
        // Surface samples.
        let edge = |a: [f64; 3], b: [f64; 3]| {
            ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2) + (a[2] - b[2]).powi(2)).sqrt()
        };
        let longest = edge(t[0], t[1]).max(edge(t[1], t[2])).max(edge(t[2], t[0]));
        let n = ((longest / (0.5 * h)).ceil() as usize).max(1);
        for i in 0..=n {
            for j in 0..=(n - i) {
                let (u, v) = (i as f64 / n as f64, j as f64 / n as f64);
                let p =
                    [0, 1, 2].map(|k| t[0][k] + u * (t[1][k] - t[0][k]) + v * (t[2][k] - t[0][k]));
                surface.insert(p.map(|v| (v * 1e4).round() as i64));
            }
        }
        // Crossings of the vertical lines through cell centres.
        let (x0, x1) = (
            t[0][0].min(t[1][0]).min(t[2][0]),
            t[0][0].max(t[1][0]).max(t[2][0]),
        );
        let (y0, y1) = (
            t[0][1].min(t[1][1]).min(t[2][1]),
            t[0][1].max(t[1][1]).max(t[2][1]),
        );
        let det =
            (t[1][0] - t[0][0]) * (t[2][1] - t[0][1]) - (t[2][0] - t[0][0]) * (t[1][1] - t[0][1]);
        if det.abs() < 1e-14 {
            continue;
        }
        for i in (x0 / h).floor() as i64..=(x1 / h).floor() as i64 {
            for j in (y0 / h).floor() as i64..=(y1 / h).floor() as i64 {
                let (x, y) = ((i as f64 + 0.5) * h, (j as f64 + 0.5) * h);
                let u = ((x - t[0][0]) * (t[2][1] - t[0][1]) - (t[2][0] - t[0][0]) * (y - t[0][1]))
                    / det;
                let v = ((t[1][0] - t[0][0]) * (y - t[0][1]) - (x - t[0][0]) * (t[1][1] - t[0][1]))
                    / det;
                if u < 0.0 || v < 0.0 || u + v > 1.0 {
                    continue;
                }
                let z = t[0][2] + u * (t[1][2] - t[0][2]) + v * (t[2][2] - t[0][2]);
                columns.entry([i, j]).or_default().push(z);
            }
        }
    }
    for ([i, j], mut zs) in columns {
        zs.sort_by(f64::total_cmp);
        zs.dedup_by(|a, b| (*a - *b).abs() < 1e-7);
        let spans: Vec<(f64, f64)> = if zs.len() % 2 == 0 {
            zs.chunks(2).map(|c| (c[0], c[1])).collect()
        } else {
            vec![(zs[0], zs[zs.len() - 1])]
        };
        for (a, b) in spans {
            for k in (a / h).floor() as i64..=(b / h).floor() as i64 {
                let zc = (k as f64 + 0.5) * h;
                if zc >= a && zc <= b {
                    cells.insert([i, j, k]);
                }
            }
        }
    }
}

/// Points filling the solids of all mesh collisions of `link` (link frame): surface samples
/// and interior voxel-cell centres.
fn link_solid_points(urdf_dir: &Path, link: &urdf_rs::Link) -> Result<Vec<[f64; 3]>> {
    let mut cells = BTreeSet::new();
    let mut surface = BTreeSet::new();
    for c in &link.collision {
        if let urdf_rs::Geometry::Mesh { filename, scale } = &c.geometry {
            let s = scale.map(|s| [s[0], s[1], s[2]]).unwrap_or([1.0; 3]);
            let tris = mesh_triangles(&resolve_mesh(urdf_dir, filename), &c.origin, s)?;
            voxelize(&tris, &mut cells, &mut surface);
        }
    }
    Ok(cells
        .iter()
        .map(|c| c.map(|v| (v as f64 + 0.5) * VOXEL))
        .chain(surface.iter().map(|p| p.map(|v| v as f64 * 1e-4)))
        .collect())
}

/// Extents of all mesh collisions of `link` in the link frame (None: the link has none).
fn link_aabb(urdf_dir: &Path, link: &urdf_rs::Link) -> Result<Option<Aabb>> {
    let pts = link_points(urdf_dir, link)?;
    Ok((!pts.is_empty()).then(|| aabb_of(&pts)))
}

fn fmt3(v: [f64; 3]) -> String {
    let f = |x: f64| {
        let s = format!("{:.6}", x);
        let s = s.trim_end_matches('0').trim_end_matches('.').to_string();
        if s == "-0" {
            "0".to_string()
        } else {
            s
        }
    };
    format!("{} {} {}", f(v[0]), f(v[1]), f(v[2]))
}

fn write_box(out: &mut String, tag: &str, center: [f64; 3], size: [f64; 3]) {
    let _ = writeln!(out, "    <{tag}>");
    let _ = writeln!(
        out,
        "      <origin xyz=\"{}\" rpy=\"0 0 0\"/>",
        fmt3(center)
    );
    let _ = writeln!(
        out,
        "      <geometry><box size=\"{}\"/></geometry>",
        fmt3(size)
    );
    let _ = writeln!(out, "    </{tag}>");
}

fn write_inertial(out: &mut String, i: &urdf_rs::Inertial) {
    let o = &i.origin;
    let _ = writeln!(out, "    <inertial>");
    let _ = writeln!(
        out,
        "      <origin xyz=\"{}\" rpy=\"{}\"/>",
        fmt3([o.xyz[0], o.xyz[1], o.xyz[2]]),
        fmt3([o.rpy[0], o.rpy[1], o.rpy[2]])
    );
    let _ = writeln!(out, "      <mass value=\"{}\"/>", i.mass.value);
    let n = &i.inertia;
    let _ = writeln!(
        out,
        "      <inertia ixx=\"{}\" ixy=\"{}\" ixz=\"{}\" iyy=\"{}\" iyz=\"{}\" izz=\"{}\"/>",
        n.ixx, n.ixy, n.ixz, n.iyy, n.iyz, n.izz
    );
    let _ = writeln!(out, "    </inertial>");
}

fn joint_type(t: &urdf_rs::JointType) -> Result<&'static str> {
    Ok(match t {
        urdf_rs::JointType::Revolute => "revolute",
        urdf_rs::JointType::Continuous => "continuous",
        urdf_rs::JointType::Prismatic => "prismatic",
        urdf_rs::JointType::Fixed => "fixed",
        other => bail!("joint type {other:?} is not used by the PR2 model"),
    })
}

/// Derives the model text from the reference folder.
pub fn derive(reference: &Path) -> Result<String> {
    let urdf_path = reference.join("urdf/pr2_simplified.urdf");
    let robot = urdf_rs::read_file(&urdf_path)
        .with_context(|| format!("reading reference URDF {}", urdf_path.display()))?;
    let urdf_dir = urdf_path.parent().unwrap_or(reference);
    let links: BTreeMap<&str, &urdf_rs::Link> =
        robot.links.iter().map(|l| (l.name.as_str(), l)).collect();
    let parent_joint: BTreeMap<&str, &urdf_rs::Joint> = robot
        .joints
        .iter()
        .map(|j| (j.child.link.as_str(), j))
        .collect();

    // Ancestors of the terminal links.
    let mut kept: BTreeSet<&str> = BTreeSet::new();
    for t in TERMINALS {
        if !links.contains_key(t) {
            bail!("reference URDF has no link {t:?}");
        }
        let mut cur = t;
        loop {
            kept.insert(cur);
            match parent_joint.get(cur) {
                Some(j) => cur = j.parent.link.as_str(),
                None => break,
            }
        }
    }

    let mut out = String::new();
    out.push_str("<?xml version=\"1.0\"?>\n");
    out.push_str(
        "<!-- Generated by `cargo xtask pr2-urdf` (xtask/src/pr2_urdf.rs) from the PR2 reference facts\n     \
         (Willow Garage pr2_description, BSD; Drake edit with planar base joints). Do not edit by hand:\n     \
         joint origins, axes, limits and masses are the reference's; collision and visual shapes are\n     \
         boxes fitted to the reference meshes; each gripper is two prismatic parallel fingers. -->\n",
    );
    out.push_str("<robot name=\"pr2\">\n");

    // Links in the reference's order.
    for link in &robot.links {
        if !kept.contains(link.name.as_str()) {
            continue;
        }
        let _ = writeln!(out, "  <link name=\"{}\">", link.name);
        if link.inertial.mass.value > 0.0 {
            write_inertial(&mut out, &link.inertial);
        }
        let pts = link_solid_points(urdf_dir, link)?;
        if !pts.is_empty() {
            for b in fit_boxes(&pts, SPLIT_DEPTH) {
                write_box(&mut out, "visual", b.center(), b.size());
                write_box(&mut out, "collision", b.center(), b.size());
            }
        }
        out.push_str("  </link>\n");
    }
    for j in &robot.joints {
        if !(kept.contains(j.parent.link.as_str()) && kept.contains(j.child.link.as_str())) {
            continue;
        }
        let ty = joint_type(&j.joint_type)?;
        let _ = writeln!(out, "  <joint name=\"{}\" type=\"{ty}\">", j.name);
        let _ = writeln!(out, "    <parent link=\"{}\"/>", j.parent.link);
        let _ = writeln!(out, "    <child link=\"{}\"/>", j.child.link);
        let o = &j.origin;
        let _ = writeln!(
            out,
            "    <origin xyz=\"{}\" rpy=\"{}\"/>",
            fmt3([o.xyz[0], o.xyz[1], o.xyz[2]]),
            fmt3([o.rpy[0], o.rpy[1], o.rpy[2]])
        );
        if ty != "fixed" {
            let a = &j.axis.xyz;
            let _ = writeln!(out, "    <axis xyz=\"{}\"/>", fmt3([a[0], a[1], a[2]]));
            let l = &j.limit;
            if ty == "continuous" {
                let _ = writeln!(
                    out,
                    "    <limit effort=\"{}\" velocity=\"{}\"/>",
                    l.effort, l.velocity
                );
            } else {
                let _ = writeln!(
                    out,
                    "    <limit lower=\"{}\" upper=\"{}\" effort=\"{}\" velocity=\"{}\"/>",
                    l.lower, l.upper, l.effort, l.velocity
                );
            }
        }
        out.push_str("  </joint>\n");
    }

    // Parallel grippers from the finger and finger-tip facts.
    for side in ["r", "l"] {
        let palm = format!("{side}_gripper_palm_link");
        let finger_j = find_joint(&robot, &format!("{side}_gripper_l_finger_joint"))?;
        let tip_j = find_joint(&robot, &format!("{side}_gripper_l_finger_tip_joint"))?;
        let finger_l = links
            .get(finger_j.child.link.as_str())
            .context("finger link missing")?;
        let tip_l = links
            .get(tip_j.child.link.as_str())
            .context("finger tip link missing")?;
        // Finger and tip extents in the palm frame at zero finger angle.
        let mut fb = link_aabb(urdf_dir, finger_l)?.context("finger has no collision mesh")?;
        let tb_local = link_aabb(urdf_dir, tip_l)?.context("finger tip has no mesh")?;
        let shift = |b: &Aabb, o: &urdf_rs::Pose| {
            let mut r = Aabb::empty();
            for c in 0..8 {
                let p = [0, 1, 2].map(|i| if c >> i & 1 == 1 { b.hi[i] } else { b.lo[i] });
                r.add(transform(o, p));
            }
            r
        };
        let mut tip_in_finger = shift(&tb_local, &tip_j.origin);
        tip_in_finger = shift(&tip_in_finger, &finger_j.origin);
        fb = shift(&fb, &finger_j.origin);
        let mut both = fb;
        both.union(&tip_in_finger);
        let tip_size = tip_in_finger.size();
        // A finger: x from the finger joint to the tip's end, z of both, y = pad thickness.
        let x_lo = finger_j.origin.xyz[0];
        let len = both.hi[0] - x_lo;
        let height = tip_size[2];
        let thick = tip_size[1].clamp(0.005, 0.02);
        let mass = finger_l.inertial.mass.value + tip_l.inertial.mass.value;
        for (finger, sign) in [("l", 1.0), ("r", -1.0)] {
            let name = format!("{side}_gripper_{finger}_finger_link");
            let _ = writeln!(out, "  <link name=\"{name}\">");
            let _ = writeln!(out, "    <inertial>");
            let _ = writeln!(
                out,
                "      <origin xyz=\"{}\" rpy=\"0 0 0\"/>",
                fmt3([0.5 * len, sign * 0.5 * thick, 0.0])
            );
            let _ = writeln!(out, "      <mass value=\"{mass}\"/>");
            let _ = writeln!(
                out,
                "      <inertia ixx=\"0.0001\" ixy=\"0\" ixz=\"0\" iyy=\"0.0002\" iyz=\"0\" izz=\"0.0002\"/>"
            );
            let _ = writeln!(out, "    </inertial>");
            for tag in ["visual", "collision"] {
                write_box(
                    &mut out,
                    tag,
                    [0.5 * len, sign * 0.5 * thick, 0.0],
                    [len, thick, height],
                );
            }
            out.push_str("  </link>\n");
            let _ = writeln!(
                out,
                "  <joint name=\"{side}_gripper_{finger}_finger_joint\" type=\"prismatic\">"
            );
            let _ = writeln!(out, "    <parent link=\"{palm}\"/>");
            let _ = writeln!(out, "    <child link=\"{name}\"/>");
            let _ = writeln!(
                out,
                "    <origin xyz=\"{}\" rpy=\"0 0 0\"/>",
                fmt3([x_lo, 0.0, 0.0])
            );
            let _ = writeln!(out, "    <axis xyz=\"{}\"/>", fmt3([0.0, sign, 0.0]));
            let _ = writeln!(
                out,
                "    <limit lower=\"0\" upper=\"{}\" effort=\"1000\" velocity=\"0.2\"/>",
                0.5 * GRIPPER_MAX_OPENING
            );
            out.push_str("  </joint>\n");
        }
    }
    out.push_str("</robot>\n");
    // The result must parse.
    urdf_rs::read_from_string(&out).context("derived URDF does not parse")?;
    Ok(out)
}

fn find_joint<'a>(robot: &'a urdf_rs::Robot, name: &str) -> Result<&'a urdf_rs::Joint> {
    robot
        .joints
        .iter()
        .find(|j| j.name == name)
        .with_context(|| format!("reference URDF has no joint {name:?}"))
}

/// Runs `cargo xtask pr2-urdf`.
pub fn run(args: &Pr2UrdfArgs) -> Result<()> {
    let text = derive(&args.reference)?;
    if let Some(dir) = args.out.parent() {
        std::fs::create_dir_all(dir)?;
    }
    std::fs::write(&args.out, &text).with_context(|| format!("writing {}", args.out.display()))?;
    let model = urdf_rs::read_from_string(&text)?;
    println!(
        "wrote {} ({} links, {} joints)",
        args.out.display(),
        model.links.len(),
        model.joints.len()
    );
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The 12 triangles of the closed box `[lo, hi]`.
    fn cube(lo: [f64; 3], hi: [f64; 3]) -> Vec<[[f64; 3]; 3]> {
        let c = |i: usize| {
            [
                if i & 1 == 0 { lo[0] } else { hi[0] },
                if i & 2 == 0 { lo[1] } else { hi[1] },
                if i & 4 == 0 { lo[2] } else { hi[2] },
            ]
        };
        let quads = [
            [0, 1, 3, 2],
            [4, 5, 7, 6],
            [0, 1, 5, 4],
            [2, 3, 7, 6],
            [0, 2, 6, 4],
            [1, 3, 7, 5],
        ];
        quads
            .iter()
            .flat_map(|q| [[c(q[0]), c(q[1]), c(q[2])], [c(q[0]), c(q[2]), c(q[3])]])
            .collect()
    }

    fn solid(tris: &[[[f64; 3]; 3]]) -> (usize, Vec<[f64; 3]>) {
        let (mut cells, mut surface) = (BTreeSet::new(), BTreeSet::new());
        voxelize(tris, &mut cells, &mut surface);
        let pts = cells
            .iter()
            .map(|c| c.map(|v| (v as f64 + 0.5) * VOXEL))
            .chain(surface.iter().map(|p| p.map(|v| v as f64 * 1e-4)))
            .collect();
        (cells.len(), pts)
    }

    #[test]
    fn a_closed_box_is_filled_and_fitted_by_itself() {
        let (lo, hi) = ([-0.1, -0.05, 0.0], [0.1, 0.15, 0.3]);
        let (n_inside, pts) = solid(&cube(lo, hi));
        // Cells whose centres lie inside: 20 × 20 × 30.
        assert_eq!(n_inside, 20 * 20 * 30);
        let boxes = fit_boxes(&pts, SPLIT_DEPTH);
        assert_eq!(boxes.len(), 1, "{boxes:?}");
        for i in 0..3 {
            assert!((boxes[0].lo[i] - lo[i]).abs() < 1e-4, "{:?}", boxes[0]);
            assert!((boxes[0].hi[i] - hi[i]).abs() < 1e-4, "{:?}", boxes[0]);
        }
    }

    #[test]
    fn an_l_shaped_solid_is_split_into_its_two_parts() {
        // Two boxes touching along a face: an L whose bounding box is 2× its volume.
        let mut tris = cube([0.0, 0.0, 0.0], [0.4, 0.1, 0.1]);
        tris.extend(cube([0.0, 0.0, 0.1], [0.1, 0.1, 0.4]));
        let (_, pts) = solid(&tris);
        let boxes = fit_boxes(&pts, SPLIT_DEPTH);
        let v: f64 = boxes.iter().map(volume).sum();
        let truth = 0.4 * 0.1 * 0.1 + 0.1 * 0.1 * 0.3;
        assert!(boxes.len() >= 2, "{boxes:?}");
        assert!(v < 1.1 * truth && v > 0.99 * truth, "{v} vs {truth}");
        // Every point of the solid is covered.
        for p in &pts {
            assert!(boxes
                .iter()
                .any(|b| (0..3).all(|i| p[i] >= b.lo[i] - 1e-9 && p[i] <= b.hi[i] + 1e-9)));
        }
    }
}
