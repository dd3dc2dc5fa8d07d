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
//! masses are copied unchanged. Every collision mesh is replaced by boxes fitted to the mesh's
//! vertices in the link frame (the low-poly `*_L.obj` is used where it exists): the bounding
//! box, split in two along the axis and coordinate that minimise the summed volume whenever
//! that saves more than 30 %, up to two levels (at most four boxes a link). The four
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

/// Boxes fitted to a vertex set: one AABB, split in two along the axis and coordinate that
/// minimise the summed volume when that saves more than 30 % (recursively, `depth` times).
fn fit_boxes(pts: &[[f64; 3]], depth: usize) -> Vec<Aabb> {
    let whole = aabb_of(pts);
    if depth == 0 || pts.len() < 8 {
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
        Some((v, axis, cut)) if v < 0.7 * volume(&whole) => {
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
        let pts = link_points(urdf_dir, link)?;
        if !pts.is_empty() {
            for b in fit_boxes(&pts, 2) {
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
