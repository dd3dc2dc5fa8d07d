//! The kitchen's objects as plain geometry (ch. 3 spec §4.1, Fig. 3-3): cups, the spoon, the
//! stirrer, the coaster block and the faucet. Each object's reference point is the bottom
//! centre of the object standing upright, so "on the table at x" is the pose `(x, 0, 0)`.

use super::consts::*;
use super::error::{positive, K2dError};
use super::geometry::Part;
use std::f64::consts::PI;

/// A cup: a bottom and two walls (spec §4.1).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CupSpec {
    /// Outer width.
    pub width: f64,
    /// Outer height.
    pub height: f64,
    /// Wall and bottom thickness.
    pub wall: f64,
}

impl CupSpec {
    /// A cup with the default wall thickness 0.5, checked.
    pub fn new(width: f64, height: f64) -> Result<Self, K2dError> {
        let spec = Self {
            width,
            height,
            wall: CUP_WALL,
        };
        spec.validate()?;
        Ok(spec)
    }

    /// Rejects cups without an interior: non-positive sizes, walls that meet, a bottom that
    /// fills the cup.
    pub fn validate(&self) -> Result<(), K2dError> {
        positive("cup width", self.width)?;
        positive("cup height", self.height)?;
        positive("cup wall", self.wall)?;
        if self.width <= 2.0 * self.wall + 2.0 * PARTICLE_RADIUS {
            return Err(K2dError::InvalidParameter {
                what: "cup width",
                value: self.width,
                reason: "leaves no interior between the two walls",
            });
        }
        if self.height <= self.wall + 2.0 * PARTICLE_RADIUS {
            return Err(K2dError::InvalidParameter {
                what: "cup height",
                value: self.height,
                reason: "leaves no interior above the bottom",
            });
        }
        Ok(())
    }

    /// Bottom plus two walls, reference point at the bottom centre.
    pub fn parts(&self) -> Vec<Part> {
        let (w, h, d) = (self.width, self.height, self.wall);
        vec![
            Part::Box {
                center: [0.0, d / 2.0],
                half: [(w - d) / 2.0, d / 2.0],
            },
            Part::Box {
                center: [-w / 2.0 + d / 2.0, h / 2.0],
                half: [d / 2.0, h / 2.0],
            },
            Part::Box {
                center: [w / 2.0 - d / 2.0, h / 2.0],
                half: [d / 2.0, h / 2.0],
            },
        ]
    }

    /// Whether a point in the cup's frame is "in the cup": inside its outer rectangle
    /// `[−w/2, w/2] × [0, h]`, as the reference code counts.
    pub fn contains_local(&self, p: [f64; 2]) -> bool {
        p[0] >= -self.width / 2.0 && p[0] <= self.width / 2.0 && p[1] >= 0.0 && p[1] <= self.height
    }

    /// Particles per row and rows that fit below the rim when filling (see
    /// [`super::World::fill_cup`]).
    pub fn particle_grid(&self) -> (usize, usize) {
        let inner_w = self.width - 2.0 * self.wall;
        let inner_h = self.height - self.wall;
        let per_row = (inner_w / (2.0 * PARTICLE_RADIUS) + 1e-9).floor() as usize;
        let rows = (inner_h / (2.0 * PARTICLE_RADIUS) + 1e-9).floor() as usize;
        (per_row, rows)
    }
}

/// The spoon: a handle above a half-disc bowl that opens to the left when upright (it holds
/// particles after turning by −π/2).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SpoonSpec {
    /// Handle width and bowl wall thickness.
    pub thickness: f64,
    /// Handle length.
    pub handle: f64,
    /// Outer radius of the bowl.
    pub bowl_radius: f64,
}

impl Default for SpoonSpec {
    fn default() -> Self {
        Self {
            thickness: SPOON_THICKNESS,
            handle: SPOON_HANDLE,
            bowl_radius: SPOON_BOWL_RADIUS,
        }
    }
}

impl SpoonSpec {
    /// Rejects non-positive sizes and a wall as thick as the bowl.
    pub fn validate(&self) -> Result<(), K2dError> {
        positive("spoon thickness", self.thickness)?;
        positive("spoon handle", self.handle)?;
        positive("spoon bowl radius", self.bowl_radius)?;
        if self.thickness >= self.bowl_radius {
            return Err(K2dError::InvalidParameter {
                what: "spoon thickness",
                value: self.thickness,
                reason: "must be smaller than the bowl radius",
            });
        }
        Ok(())
    }

    /// Handle box plus nine ring segments approximating the half-disc bowl.
    pub fn parts(&self) -> Vec<Part> {
        let (d, h, r) = (self.thickness, self.handle, self.bowl_radius);
        let mut parts = vec![Part::Box {
            center: [0.0, (2.0 * r - d + h + 2.0 * r) / 2.0],
            half: [d / 2.0, (h + d) / 2.0],
        }];
        let n = 10;
        let point = |a: f64, rho: f64| [rho * a.sin(), r + rho * a.cos()];
        for i in 0..n - 1 {
            let a0 = PI * i as f64 / (n - 1) as f64;
            let a1 = PI * (i + 1) as f64 / (n - 1) as f64;
            let quad = vec![
                point(a0, r - d),
                point(a1, r - d),
                point(a1, r),
                point(a0, r),
            ];
            parts.push(Part::Polygon {
                vertices: counter_clockwise(quad),
            });
        }
        parts
    }

    /// Centre of the bowl's disc in the spoon frame.
    pub fn bowl_center(&self) -> [f64; 2] {
        [0.0, self.bowl_radius]
    }

    /// Whether a spoon-frame point lies in the bowl (the inner disc, as the reference code
    /// counts).
    pub fn in_bowl_local(&self, p: [f64; 2]) -> bool {
        let c = self.bowl_center();
        let rr = self.bowl_radius - self.thickness;
        (p[0] - c[0]).powi(2) + (p[1] - c[1]).powi(2) < rr * rr
    }

    /// Particles the bowl holds when full: half-disc area over the area of a particle's
    /// bounding square, `(½π r²) / (4 r_p²)` ≈ 157 (spec §4.3).
    pub fn capacity(&self) -> f64 {
        0.5 * PI * self.bowl_radius.powi(2) / (4.0 * PARTICLE_RADIUS * PARTICLE_RADIUS)
    }
}

/// The stirrer: a rod with a disc at its tip.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StirrerSpec {
    /// Rod width.
    pub width: f64,
    /// Rod length.
    pub length: f64,
    /// Tip disc radius.
    pub tip_radius: f64,
}

impl Default for StirrerSpec {
    fn default() -> Self {
        Self {
            width: STIRRER_WIDTH,
            length: STIRRER_LENGTH,
            tip_radius: STIRRER_TIP_RADIUS,
        }
    }
}

impl StirrerSpec {
    /// Rejects non-positive sizes.
    pub fn validate(&self) -> Result<(), K2dError> {
        positive("stirrer width", self.width)?;
        positive("stirrer length", self.length)?;
        positive("stirrer tip radius", self.tip_radius)?;
        Ok(())
    }

    /// Tip disc plus rod; the reference point is the bottom of the disc.
    pub fn parts(&self) -> Vec<Part> {
        vec![
            Part::Circle {
                center: [0.0, self.tip_radius],
                radius: self.tip_radius,
            },
            Part::Box {
                center: [0.0, self.tip_radius + self.length / 2.0],
                half: [self.width / 2.0, self.length / 2.0],
            },
        ]
    }
}

/// The coaster block.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BlockSpec {
    /// Width.
    pub width: f64,
    /// Height.
    pub height: f64,
}

impl Default for BlockSpec {
    fn default() -> Self {
        Self {
            width: BLOCK_WIDTH,
            height: BLOCK_HEIGHT,
        }
    }
}

impl BlockSpec {
    /// Rejects non-positive sizes.
    pub fn validate(&self) -> Result<(), K2dError> {
        positive("block width", self.width)?;
        positive("block height", self.height)?;
        Ok(())
    }

    /// One box, reference point at the bottom centre.
    pub fn parts(&self) -> Vec<Part> {
        vec![Part::Box {
            center: [0.0, self.height / 2.0],
            half: [self.width / 2.0, self.height / 2.0],
        }]
    }
}

/// The faucet: a post standing on the table, an arm to the left and a nozzle pointing down.
/// While a non-liquid body is in the column below the nozzle it releases particles.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FaucetSpec {
    /// x of the post's left face.
    pub x: f64,
    /// Post height.
    pub height: f64,
    /// Arm length.
    pub arm: f64,
    /// Thickness of post, arm and nozzle.
    pub thickness: f64,
    /// Particles released per step while the sensor is touched (0.2: one every five steps).
    pub frequency: f64,
    /// Standard deviation of the spawn position.
    pub spread: f64,
}

impl FaucetSpec {
    /// A faucet of the reference size with its post at `x`.
    pub fn at(x: f64) -> Self {
        Self {
            x,
            height: FAUCET_HEIGHT,
            arm: FAUCET_ARM,
            thickness: FAUCET_THICKNESS,
            frequency: FAUCET_FREQUENCY,
            spread: FAUCET_SPREAD,
        }
    }

    /// Rejects non-finite positions and non-positive sizes, and an arm shorter than the nozzle.
    pub fn validate(&self) -> Result<(), K2dError> {
        super::error::finite("faucet x", self.x)?;
        positive("faucet height", self.height)?;
        positive("faucet arm", self.arm)?;
        positive("faucet thickness", self.thickness)?;
        positive("faucet frequency", self.frequency)?;
        super::error::finite("faucet spread", self.spread)?;
        if self.arm <= self.thickness || self.height <= 3.0 * self.thickness {
            return Err(K2dError::InvalidParameter {
                what: "faucet arm",
                value: self.arm,
                reason: "arm and post must be longer than the nozzle",
            });
        }
        Ok(())
    }

    /// Post, arm and nozzle in world coordinates (the faucet is static).
    pub fn parts(&self) -> Vec<Part> {
        let (x0, hh, a, d) = (self.x, self.height, self.arm, self.thickness);
        vec![
            Part::Box {
                center: [x0 + d / 2.0, hh / 2.0],
                half: [d / 2.0, hh / 2.0],
            },
            Part::Box {
                center: [x0 - a / 2.0, hh - d / 2.0],
                half: [a / 2.0, d / 2.0],
            },
            Part::Box {
                center: [x0 - a + d / 2.0, hh - 1.5 * d],
                half: [d / 2.0, d / 2.0],
            },
        ]
    }

    /// Where particles appear (below the nozzle).
    pub fn nozzle(&self) -> [f64; 2] {
        [
            self.x - self.arm + self.thickness / 2.0,
            self.height - 3.0 * self.thickness,
        ]
    }

    /// The sensor column below the nozzle: `(x_min, x_max, y_min, y_max)`.
    pub fn sensor(&self) -> (f64, f64, f64, f64) {
        let nx = self.nozzle()[0];
        (nx - 0.2, nx + 0.2, 0.0, self.height - 2.0 * self.thickness)
    }
}

/// What an object is, with its geometry.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum ObjectKind {
    /// A cup.
    Cup(CupSpec),
    /// The spoon.
    Spoon(SpoonSpec),
    /// The stirrer.
    Stirrer(StirrerSpec),
    /// The coaster block.
    Block(BlockSpec),
}

impl ObjectKind {
    /// Short name of the kind, for messages.
    pub fn label(&self) -> &'static str {
        match self {
            ObjectKind::Cup(_) => "cup",
            ObjectKind::Spoon(_) => "spoon",
            ObjectKind::Stirrer(_) => "stirrer",
            ObjectKind::Block(_) => "block",
        }
    }

    /// Checks the geometry.
    pub fn validate(&self) -> Result<(), K2dError> {
        match self {
            ObjectKind::Cup(s) => s.validate(),
            ObjectKind::Spoon(s) => s.validate(),
            ObjectKind::Stirrer(s) => s.validate(),
            ObjectKind::Block(s) => s.validate(),
        }
    }

    /// Convex parts in the object frame.
    pub fn parts(&self) -> Vec<Part> {
        match self {
            ObjectKind::Cup(s) => s.parts(),
            ObjectKind::Spoon(s) => s.parts(),
            ObjectKind::Stirrer(s) => s.parts(),
            ObjectKind::Block(s) => s.parts(),
        }
    }

    /// `(density, friction)` of the material.
    pub fn material(&self) -> (f64, f64) {
        match self {
            ObjectKind::Cup(_) | ObjectKind::Spoon(_) => (CUP_DENSITY, CUP_FRICTION),
            ObjectKind::Stirrer(_) => (STIRRER_DENSITY, STIRRER_FRICTION),
            ObjectKind::Block(_) => (BLOCK_DENSITY, BLOCK_FRICTION),
        }
    }

    /// Height of the upright object's bounding box.
    pub fn height(&self) -> f64 {
        match self {
            ObjectKind::Cup(s) => s.height,
            ObjectKind::Spoon(s) => 2.0 * s.bowl_radius + s.handle,
            ObjectKind::Stirrer(s) => s.tip_radius + s.length,
            ObjectKind::Block(s) => s.height,
        }
    }

    /// Width of the upright object where the fingers close on it.
    pub fn grasp_width(&self) -> f64 {
        match self {
            ObjectKind::Cup(s) => s.width,
            ObjectKind::Spoon(s) => s.thickness,
            ObjectKind::Stirrer(s) => s.width,
            ObjectKind::Block(s) => s.width,
        }
    }

    /// Gripper position in the object frame for a grasp at `ratio ∈ [0, 1]` (reference code's
    /// `grasp_translation`): cups and blocks are held from the side at a height between the
    /// bottom and the top; spoon and stirrer along the handle above the bowl or tip.
    pub fn grasp_offset(&self, ratio: f64) -> [f64; 2] {
        match self {
            ObjectKind::Spoon(s) => [
                0.0,
                2.0 * s.bowl_radius
                    + FINGER_HEIGHT / 2.0
                    + EPS
                    + (0.9 * s.handle - 2.0 * EPS) * ratio,
            ],
            ObjectKind::Stirrer(s) => [
                0.0,
                2.0 * s.tip_radius
                    + FINGER_HEIGHT / 2.0
                    + EPS
                    + (0.9 * s.length - 2.0 * EPS) * ratio,
            ],
            _ => [
                0.0,
                ratio * (self.height() - EPS) + FINGER_HEIGHT / 2.0 + EPS / 2.0,
            ],
        }
    }
}

/// Reorders a convex polygon counter-clockwise.
fn counter_clockwise(mut v: Vec<[f64; 2]>) -> Vec<[f64; 2]> {
    let n = v.len();
    let area2: f64 = (0..n)
        .map(|i| {
            let a = v[i];
            let b = v[(i + 1) % n];
            a[0] * b[1] - b[0] * a[1]
        })
        .sum();
    if area2 < 0.0 {
        v.reverse();
    }
    v
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn impossible_cups_are_rejected_by_value() {
        let e = CupSpec::new(0.0, 4.0).unwrap_err();
        assert!(
            matches!(e, K2dError::InvalidParameter { what: "cup width", value, .. } if value == 0.0)
        );
        assert!(CupSpec::new(1.0, 4.0).is_err(), "walls meet");
        assert!(CupSpec::new(4.0, 0.5).is_err(), "no room above the bottom");
        assert!(CupSpec::new(f64::NAN, 4.0).is_err());
        assert!(CupSpec::new(4.0, 4.0).is_ok());
    }

    #[test]
    fn spoon_capacity_is_the_spec_value() {
        let c = SpoonSpec::default().capacity();
        // (½π·1²)/(4·0.05²) = 157.08 (spec §4.3).
        assert!((c - 157.079_632_679).abs() < 1e-6, "{c}");
    }

    #[test]
    fn spoon_parts_are_convex_and_inside_the_bowl_ring() {
        let s = SpoonSpec::default();
        for p in s.parts().iter().skip(1) {
            let Ok(vs) = p.outline() else { panic!() };
            for v in vs {
                let r = (v[0].powi(2) + (v[1] - 1.0).powi(2)).sqrt();
                assert!(r > 0.79 && r < 1.01, "vertex radius {r}");
                assert!(v[0] >= -1e-12, "bowl opens to the left");
            }
        }
        assert!(s.in_bowl_local([0.3, 1.0]));
        assert!(!s.in_bowl_local([0.0, 1.9]));
    }

    #[test]
    fn cup_grid_matches_the_interior() {
        let c = CupSpec::new(3.0, 3.0).unwrap();
        // Interior 2.0 wide, 2.5 tall: 20 particles per row, 25 rows.
        assert_eq!(c.particle_grid(), (20, 25));
    }
}
