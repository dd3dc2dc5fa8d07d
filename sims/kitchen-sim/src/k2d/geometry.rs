//! Planar poses and the convex parts bodies are made of, in `f64`; conversion to rapier's
//! `f32` types happens only here.

use rapier2d::math::{Pose as RPose, Vector as RVec};
use rapier2d::prelude::SharedShape;

/// A planar pose: position and rotation angle (radians, counter-clockwise).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Pose {
    /// x coordinate.
    pub x: f64,
    /// y coordinate.
    pub y: f64,
    /// Rotation angle.
    pub angle: f64,
}

impl Pose {
    /// A pose from its three coordinates.
    pub const fn new(x: f64, y: f64, angle: f64) -> Self {
        Self { x, y, angle }
    }

    /// The position part.
    pub fn xy(&self) -> [f64; 2] {
        [self.x, self.y]
    }

    /// Maps a point given in this pose's frame to the world frame.
    pub fn apply(&self, p: [f64; 2]) -> [f64; 2] {
        let r = rotate(p, self.angle);
        [self.x + r[0], self.y + r[1]]
    }

    /// Maps a world point into this pose's frame (inverse of [`Pose::apply`]).
    pub fn apply_inverse(&self, p: [f64; 2]) -> [f64; 2] {
        rotate([p[0] - self.x, p[1] - self.y], -self.angle)
    }

    /// `self ∘ other`: the pose `other`, given in this pose's frame, in the world frame.
    pub fn compose(&self, other: &Pose) -> Pose {
        let p = self.apply(other.xy());
        Pose::new(p[0], p[1], self.angle + other.angle)
    }

    /// The pose `other` expressed in this pose's frame (`self⁻¹ ∘ other`).
    pub fn relative(&self, other: &Pose) -> Pose {
        let p = self.apply_inverse(other.xy());
        Pose::new(p[0], p[1], other.angle - self.angle)
    }

    /// Linear interpolation of all three coordinates (no angle wrapping: the gripper turns the
    /// way the numbers say).
    pub fn lerp(&self, other: &Pose, t: f64) -> Pose {
        Pose::new(
            self.x + t * (other.x - self.x),
            self.y + t * (other.y - self.y),
            self.angle + t * (other.angle - self.angle),
        )
    }

    /// Whether all coordinates are finite.
    pub fn is_finite(&self) -> bool {
        self.x.is_finite() && self.y.is_finite() && self.angle.is_finite()
    }

    /// The reference code's pose metric: Euclidean distance of the positions plus the distance
    /// of the angles' unit vectors.
    pub fn metric(&self, other: &Pose) -> f64 {
        let d = ((self.x - other.x).powi(2) + (self.y - other.y).powi(2)).sqrt();
        let (s1, c1) = self.angle.sin_cos();
        let (s2, c2) = other.angle.sin_cos();
        d + ((s1 - s2).powi(2) + (c1 - c2).powi(2)).sqrt()
    }

    /// The same pose as rapier's `f32` isometry.
    pub(crate) fn to_rapier(self) -> RPose {
        RPose::new(RVec::new(self.x as f32, self.y as f32), self.angle as f32)
    }

    /// A rapier isometry as a pose.
    pub(crate) fn from_rapier(p: &RPose) -> Pose {
        Pose::new(
            p.translation.x as f64,
            p.translation.y as f64,
            p.rotation.angle() as f64,
        )
    }
}

/// Rotates a vector by `angle`.
pub fn rotate(v: [f64; 2], angle: f64) -> [f64; 2] {
    let (s, c) = angle.sin_cos();
    [c * v[0] - s * v[1], s * v[0] + c * v[1]]
}

/// One convex piece of a body, in the body's frame.
#[derive(Debug, Clone, PartialEq)]
pub enum Part {
    /// An axis-aligned (in the body frame) box.
    Box {
        /// Centre.
        center: [f64; 2],
        /// Half extents.
        half: [f64; 2],
    },
    /// A convex polygon, counter-clockwise.
    Polygon {
        /// Vertices.
        vertices: Vec<[f64; 2]>,
    },
    /// A disc.
    Circle {
        /// Centre.
        center: [f64; 2],
        /// Radius.
        radius: f64,
    },
}

impl Part {
    /// The part as a parry shape plus its pose in the body frame.
    pub(crate) fn shape(&self) -> (SharedShape, RPose) {
        match self {
            Part::Box { center, half } => (
                SharedShape::cuboid(half[0] as f32, half[1] as f32),
                Pose::new(center[0], center[1], 0.0).to_rapier(),
            ),
            Part::Circle { center, radius } => (
                SharedShape::ball(*radius as f32),
                Pose::new(center[0], center[1], 0.0).to_rapier(),
            ),
            Part::Polygon { vertices } => {
                let pts: Vec<RVec> = vertices
                    .iter()
                    .map(|v| RVec::new(v[0] as f32, v[1] as f32))
                    .collect();
                // The vertices come from our own constructors (convex, counter-clockwise);
                // a degenerate polygon falls back to its hull, then to a tiny ball.
                let shape = SharedShape::convex_polyline(pts.clone())
                    .or_else(|| SharedShape::convex_hull(&pts))
                    .unwrap_or_else(|| SharedShape::ball(1e-3));
                (shape, RPose::IDENTITY)
            }
        }
    }

    /// The outline in the body frame: polygon vertices, or `None` with the disc for circles.
    pub fn outline(&self) -> Result<Vec<[f64; 2]>, ([f64; 2], f64)> {
        match self {
            Part::Box { center, half } => Ok(vec![
                [center[0] - half[0], center[1] - half[1]],
                [center[0] + half[0], center[1] - half[1]],
                [center[0] + half[0], center[1] + half[1]],
                [center[0] - half[0], center[1] + half[1]],
            ]),
            Part::Polygon { vertices } => Ok(vertices.clone()),
            Part::Circle { center, radius } => Err((*center, *radius)),
        }
    }

    /// Largest distance of the part from the body origin.
    pub fn max_radius(&self) -> f64 {
        match self.outline() {
            Ok(vs) => vs
                .iter()
                .map(|v| (v[0] * v[0] + v[1] * v[1]).sqrt())
                .fold(0.0, f64::max),
            Err((c, r)) => (c[0] * c[0] + c[1] * c[1]).sqrt() + r,
        }
    }

    /// Whether a body-frame point lies inside the part.
    pub fn contains(&self, p: [f64; 2]) -> bool {
        match self.outline() {
            Ok(vs) => {
                let n = vs.len();
                (0..n).all(|i| {
                    let a = vs[i];
                    let b = vs[(i + 1) % n];
                    (b[0] - a[0]) * (p[1] - a[1]) - (b[1] - a[1]) * (p[0] - a[0]) >= 0.0
                })
            }
            Err((c, r)) => (p[0] - c[0]).powi(2) + (p[1] - c[1]).powi(2) <= r * r,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn compose_and_relative_are_inverse() {
        let a = Pose::new(1.0, -2.0, 0.7);
        let b = Pose::new(-0.3, 4.0, -1.9);
        let r = a.relative(&b);
        let back = a.compose(&r);
        assert!((back.x - b.x).abs() < 1e-12);
        assert!((back.y - b.y).abs() < 1e-12);
        assert!((back.angle - b.angle).abs() < 1e-12);
        let p = [0.4, 0.9];
        let q = a.apply_inverse(a.apply(p));
        assert!((q[0] - p[0]).abs() < 1e-12 && (q[1] - p[1]).abs() < 1e-12);
    }

    #[test]
    fn part_containment_matches_geometry() {
        let b = Part::Box {
            center: [1.0, 0.0],
            half: [0.5, 2.0],
        };
        assert!(b.contains([1.2, 1.9]));
        assert!(!b.contains([1.6, 0.0]));
        let c = Part::Circle {
            center: [0.0, 1.0],
            radius: 0.5,
        };
        assert!(c.contains([0.0, 1.4]));
        assert!(!c.contains([0.4, 1.4]));
        assert!((c.max_radius() - 1.5).abs() < 1e-12);
    }
}
