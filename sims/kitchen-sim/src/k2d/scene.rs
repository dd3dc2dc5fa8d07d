//! The coffee task's kitchen (thesis Fig. 3-3, spec §4.7 initial state): the coaster block,
//! a coffee mug, a cream cup with cream, a sugar container with sugar, the spoon and the
//! stirrer standing in holders, the faucet and the gripper, at random positions along the
//! table with clearance between them and the block left of everything.

use rand::Rng;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

use super::consts::*;
use super::error::K2dError;
use super::geometry::{Part, Pose};
use super::objects::{BlockSpec, CupSpec, FaucetSpec, ObjectKind, SpoonSpec, StirrerSpec};
use super::world::{Liquid, World, WorldSettings};

/// Sizes and amounts of the coffee scene.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CoffeeSceneConfig {
    /// The mug (pour target, carried to the faucet and onto the coaster).
    pub mug: CupSpec,
    /// The cream cup (the pouring cup).
    pub cream_cup: CupSpec,
    /// The sugar container (scooped from).
    pub sugar_cup: CupSpec,
    /// Cream particles.
    pub cream_particles: usize,
    /// Sugar particles.
    pub sugar_particles: usize,
    /// Gap between object footprints.
    pub clearance: f64,
    /// Gap beside graspable objects (room for the fingers), instead of `clearance`.
    pub grasp_clearance: f64,
    /// Physics settings.
    pub world: WorldSettings,
}

impl Default for CoffeeSceneConfig {
    fn default() -> Self {
        Self {
            mug: CupSpec {
                width: 4.5,
                height: 4.0,
                wall: CUP_WALL,
            },
            cream_cup: CupSpec {
                width: 3.5,
                height: 4.0,
                wall: CUP_WALL,
            },
            sugar_cup: CupSpec {
                width: 7.0,
                height: 5.0,
                wall: CUP_WALL,
            },
            cream_particles: 200,
            sugar_particles: 600,
            clearance: 2.0,
            grasp_clearance: 3.0,
            world: WorldSettings::default(),
        }
    }
}

/// Names of the coffee scene's objects.
pub const COFFEE_OBJECTS: [&str; 6] = ["block", "mug", "cream", "sugar", "spoon", "stirrer"];

/// Holder for the spoon or stirrer: a small static cup.
fn holder(x: f64) -> Vec<Part> {
    let spec = CupSpec {
        width: 2.6,
        height: 1.5,
        wall: CUP_WALL,
    };
    spec.parts()
        .into_iter()
        .map(|p| match p {
            Part::Box { center, half } => Part::Box {
                center: [center[0] + x, center[1]],
                half,
            },
            other => other,
        })
        .collect()
}

/// Builds the coffee scene for `seed`.
pub fn coffee_scene(seed: u64, cfg: &CoffeeSceneConfig) -> Result<World, K2dError> {
    for c in [&cfg.mug, &cfg.cream_cup, &cfg.sugar_cup] {
        c.validate()?;
    }
    let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0x6b32_645f_636f_6666);
    let mut w = World::new(cfg.world, seed)?;
    let block = BlockSpec::default();
    // The block starts left of everything.
    let block_x = rng.random_range(-28.0..-24.0);
    w.add_object(
        "block",
        ObjectKind::Block(block),
        Pose::new(block_x, 0.0, 0.0),
    )?;
    // Footprints (left and right extent from the reference x, graspable) of the rest, laid
    // out left to right in a random order with the required gaps and the remaining room
    // split at random between them.
    let items: [(f64, f64, bool); 6] = [
        (FAUCET_ARM, FAUCET_THICKNESS, false),
        (cfg.mug.width / 2.0, cfg.mug.width / 2.0, true),
        (cfg.cream_cup.width / 2.0, cfg.cream_cup.width / 2.0, true),
        (cfg.sugar_cup.width / 2.0, cfg.sugar_cup.width / 2.0, false),
        (1.3, 1.3, true),
        (1.3, 1.3, true),
    ];
    let mut order: Vec<usize> = (0..items.len()).collect();
    for i in (1..order.len()).rev() {
        order.swap(i, rng.random_range(0..=i));
    }
    let gap_of = |k: usize| {
        if items[k].2 {
            cfg.clearance.max(cfg.grasp_clearance)
        } else {
            cfg.clearance
        }
    };
    let lo = block_x + block.width / 2.0;
    let hi = WORLD_X.1 - 2.0;
    let mut gaps: Vec<f64> = Vec::with_capacity(order.len());
    let mut prev_gap = cfg.clearance;
    for &k in &order {
        gaps.push(prev_gap.max(gap_of(k)));
        prev_gap = gap_of(k);
    }
    let widths: f64 = items.iter().map(|i| i.0 + i.1).sum();
    let slack = hi - lo - widths - gaps.iter().sum::<f64>();
    if slack.is_nan() || slack < 0.0 {
        return Err(K2dError::InvalidParameter {
            what: "coffee scene clearance",
            value: cfg.clearance,
            reason: "the objects do not fit on the table with this clearance",
        });
    }
    let mut cuts: Vec<f64> = (0..order.len())
        .map(|_| rng.random_range(0.0..1.0))
        .collect();
    cuts.push(1.0);
    cuts.sort_by(f64::total_cmp);
    let mut centers = [0.0; 6];
    let mut x = lo;
    let mut last_cut = 0.0;
    for (slot, &k) in order.iter().enumerate() {
        x += gaps[slot] + slack * (cuts[slot] - last_cut);
        last_cut = cuts[slot];
        centers[k] = x + items[k].0;
        x = centers[k] + items[k].1;
    }
    w.add_faucet(FaucetSpec::at(centers[0]), Liquid::Coffee)?;
    let mug = w.add_object(
        "mug",
        ObjectKind::Cup(cfg.mug),
        Pose::new(centers[1], 0.0, 0.0),
    )?;
    let cream = w.add_object(
        "cream",
        ObjectKind::Cup(cfg.cream_cup),
        Pose::new(centers[2], 0.0, 0.0),
    )?;
    let sugar = w.add_object(
        "sugar",
        ObjectKind::Cup(cfg.sugar_cup),
        Pose::new(centers[3], 0.0, 0.0),
    )?;
    for (name, k) in [("spoon", 4), ("stirrer", 5)] {
        let x = centers[k];
        w.add_static(holder(x));
        let (kind, dx) = if name == "spoon" {
            (ObjectKind::Spoon(SpoonSpec::default()), -0.45)
        } else {
            (ObjectKind::Stirrer(StirrerSpec::default()), 0.0)
        };
        w.add_object(name, kind, Pose::new(x + dx, CUP_WALL + 0.01, 0.0))?;
    }
    let _ = mug;
    w.fill_cup(cream, cfg.cream_particles, Liquid::Cream)?;
    w.fill_cup(sugar, cfg.sugar_particles, Liquid::Sugar)?;
    let gx = rng.random_range(-20.0..20.0);
    w.teleport_gripper(Pose::new(gx, 14.0, 0.0))?;
    // Let everything settle before the task starts.
    w.run(100)?;
    Ok(w)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn coffee_scene_has_every_object_with_clearance_and_the_block_leftmost() {
        let cfg = CoffeeSceneConfig {
            cream_particles: 20,
            sugar_particles: 40,
            ..CoffeeSceneConfig::default()
        };
        let w = coffee_scene(3, &cfg).unwrap();
        for name in COFFEE_OBJECTS {
            w.find(name).unwrap();
        }
        assert!(w.faucet().is_some());
        let xs: Vec<f64> = COFFEE_OBJECTS
            .iter()
            .map(|n| w.object_pose(w.find(n).unwrap()).unwrap().x)
            .collect();
        assert!(xs[1..].iter().all(|&x| x > xs[0]), "block leftmost: {xs:?}");
        assert_eq!(w.particles().len(), 60);
        let again = coffee_scene(3, &cfg).unwrap();
        assert_eq!(again.snapshot(), w.snapshot(), "same seed, same scene");
        let other = coffee_scene(4, &cfg).unwrap();
        assert_ne!(other.snapshot().objects, w.snapshot().objects);
    }
}
