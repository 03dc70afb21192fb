//! The prior map: the scene's visible surfaces sampled on a regular grid, in MAP.
//!
//! Each face of each box (the shell's faces seen from inside, furniture faces from outside) is
//! walked on a grid of about `spacing` metres; a sample is kept when a point 2 mm in front of
//! it is free space (not inside furniture, not outside the shell), so faces resting on the
//! floor or against a wall, and the floor under furniture, are not in the map.

use maploc_geom::{Point, PointCloud, Pose};
use nalgebra::{Point3, Translation3, UnitQuaternion, Vector3};
use rand::Rng;
use rand_chacha::ChaCha8Rng;
use rand_distr::StandardNormal;

use crate::config::MapConfig;
use crate::misregistration::MisregistrationField;
use crate::scene::{Scene, SceneBox};

/// How far in front of a face the free-space test looks, metres.
const FRONT: f64 = 0.002;

/// One face: a corner, two edge vectors, the normal pointing into free space.
struct Face {
    origin: Vector3<f64>,
    e1: Vector3<f64>,
    e2: Vector3<f64>,
    normal: Vector3<f64>,
}

/// The six faces of a box; normals point out of it (`inward = false`) or into it.
fn faces(b: &SceneBox, inward: bool) -> [Face; 6] {
    let r = b.rotation();
    let axes = [
        r.column(0).into_owned(),
        r.column(1).into_owned(),
        r.column(2).into_owned(),
    ];
    std::array::from_fn(|k| {
        let (i, sign) = (k / 2, if k % 2 == 0 { -1.0 } else { 1.0 });
        let (j, l) = ((i + 1) % 3, (i + 2) % 3);
        let n = axes[i] * sign;
        Face {
            origin: b.center + n * b.half[i] - axes[j] * b.half[j] - axes[l] * b.half[l],
            e1: axes[j] * (2.0 * b.half[j]),
            e2: axes[l] * (2.0 * b.half[l]),
            normal: if inward { -n } else { n },
        }
    })
}

fn visible(scene: &Scene, p: &Vector3<f64>, n: &Vector3<f64>) -> bool {
    let q = p + n * FRONT;
    scene.shell.contains(&q, 0.0) && !scene.solids.iter().any(|b| b.contains(&q, 0.0))
}

/// Calls `f(face_index, point)` for each visible grid sample, faces in a fixed order (the
/// shell's six, then each solid's six).
fn for_each_sample(scene: &Scene, spacing: f64, mut f: impl FnMut(usize, Vector3<f64>)) {
    let all = std::iter::once(faces(&scene.shell, true))
        .chain(scene.solids.iter().map(|b| faces(b, false)));
    for (fi, face) in all.flat_map(|fs| fs.into_iter()).enumerate() {
        let n1 = (face.e1.norm() / spacing).ceil().max(1.0) as usize;
        let n2 = (face.e2.norm() / spacing).ceil().max(1.0) as usize;
        for a in 0..n1 {
            for b in 0..n2 {
                let p = face.origin
                    + face.e1 * ((a as f64 + 0.5) / n1 as f64)
                    + face.e2 * ((b as f64 + 0.5) / n2 as f64);
                if visible(scene, &p, &face.normal) {
                    f(fi, p);
                }
            }
        }
    }
}

/// The grid spacing to use: `spacing_m`, or the one that gives about `target_points`.
pub fn spacing_for(scene: &Scene, cfg: &MapConfig) -> f64 {
    match cfg.target_points {
        None => cfg.spacing_m,
        Some(target) => {
            // Visible area from a coarse count, then the spacing for the target density.
            let coarse = 0.05;
            let mut n = 0usize;
            for_each_sample(scene, coarse, |_, _| n += 1);
            (n as f64 * coarse * coarse / target as f64).sqrt()
        }
    }
}

/// Samples the scene's surfaces into an unorganized cloud in MAP (`t_map_world` applied),
/// with optional per-point noise and ghosting.
pub fn sample_map(
    scene: &Scene,
    cfg: &MapConfig,
    t_map_world: &Pose,
    rng: &mut ChaCha8Rng,
) -> PointCloud {
    sample_map_displaced(scene, cfg, t_map_world, None, rng)
}

/// [`sample_map`] with every point (ghosts included) moved by a misregistration field
/// before the noise: a map made on another visit. The field draws nothing from `rng`.
pub fn sample_map_displaced(
    scene: &Scene,
    cfg: &MapConfig,
    t_map_world: &Pose,
    field: Option<&MisregistrationField>,
    rng: &mut ChaCha8Rng,
) -> PointCloud {
    let spacing = spacing_for(scene, cfg);
    let mut world: Vec<(usize, Vector3<f64>)> = Vec::new();
    for_each_sample(scene, spacing, |fi, p| world.push((fi, p)));

    let mut pts: Vec<Vector3<f64>> = world.iter().map(|(_, p)| *p).collect();
    if let Some(g) = &cfg.ghosting {
        let n_faces = 6 * (1 + scene.solids.len());
        for _ in 0..g.copies {
            // One small rigid motion per ghosted face, about the face's centroid.
            let ghosts: Vec<Option<Pose>> = (0..n_faces)
                .map(|_| {
                    let pick = rng.random::<f64>() < g.fraction;
                    let dir = random_unit(rng);
                    let axis = random_unit(rng);
                    pick.then(|| {
                        Pose::from_parts(
                            Translation3::from(dir * g.offset_m),
                            UnitQuaternion::from_scaled_axis(axis * g.rotation_deg.to_radians()),
                        )
                    })
                })
                .collect();
            let mut centroid = vec![(Vector3::zeros(), 0usize); n_faces];
            for (fi, p) in &world {
                centroid[*fi].0 += p;
                centroid[*fi].1 += 1;
            }
            for (fi, p) in &world {
                if let Some(m) = &ghosts[*fi] {
                    let c = centroid[*fi].0 / centroid[*fi].1 as f64;
                    pts.push(c + (m * Point3::from(p - c)).coords);
                }
            }
        }
    }
    let points = pts
        .iter()
        .map(|p| {
            let mut q = field.map_or(*p, |f| f.apply(p));
            if cfg.noise_m > 0.0 {
                for k in 0..3 {
                    q[k] += cfg.noise_m * rng.sample::<f64, _>(StandardNormal);
                }
            }
            let m = t_map_world * Point3::from(q);
            Point::new(m.x as f32, m.y as f32, m.z as f32)
        })
        .collect();
    PointCloud::from_points(points)
}

fn random_unit(rng: &mut ChaCha8Rng) -> Vector3<f64> {
    loop {
        let v = Vector3::from_fn(|_, _| rng.random_range(-1.0..1.0));
        let n = v.norm();
        if n > 1e-3 && n <= 1.0 {
            return v / n;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::SceneKind;
    use rand::SeedableRng;

    #[test]
    fn empty_box_map_has_the_expected_count_and_lies_on_its_faces() {
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let mut scene = Scene::build(SceneKind::Corridor, false, &mut rng);
        scene.shell = SceneBox::from_min_max(Vector3::zeros(), Vector3::new(1.0, 2.0, 3.0));
        let cfg = MapConfig {
            spacing_m: 0.1,
            noise_m: 0.0,
            ..MapConfig::default()
        };
        let map = sample_map(&scene, &cfg, &Pose::identity(), &mut rng);
        // 2 * (10*20 + 10*30 + 20*30) samples.
        assert_eq!(map.len(), 2200);
        for p in &map.points {
            let on_face = [p.x, p.y, p.z]
                .iter()
                .zip([1.0f32, 2.0, 3.0])
                .any(|(c, hi)| c.abs() < 1e-6 || (c - hi).abs() < 1e-6);
            assert!(on_face, "{p:?}");
        }
    }

    #[test]
    fn hidden_faces_are_not_sampled() {
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let mut scene = Scene::build(SceneKind::Corridor, false, &mut rng);
        scene.shell = SceneBox::from_min_max(Vector3::zeros(), Vector3::new(2.0, 2.0, 2.0));
        // A cube on the floor: its bottom face and the floor under it are hidden.
        scene.solids = vec![SceneBox::from_min_max(
            Vector3::new(0.5, 0.5, 0.0),
            Vector3::new(1.5, 1.5, 1.0),
        )];
        let cfg = MapConfig {
            spacing_m: 0.1,
            noise_m: 0.0,
            ..MapConfig::default()
        };
        let map = sample_map(&scene, &cfg, &Pose::identity(), &mut rng);
        let floor_under = map
            .points
            .iter()
            .filter(|p| p.z.abs() < 1e-6 && p.x > 0.5 && p.x < 1.5 && p.y > 0.5 && p.y < 1.5);
        assert_eq!(floor_under.count(), 0);
        // Shell 6 * 400 minus 100 hidden floor samples, plus the cube's 5 visible faces.
        assert_eq!(map.len(), 6 * 400 - 100 + 5 * 100);
    }

    #[test]
    fn target_count_is_met_roughly() {
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        let scene = Scene::build(SceneKind::Room, true, &mut rng);
        let cfg = MapConfig {
            target_points: Some(50_000),
            ..MapConfig::default()
        };
        let map = sample_map(&scene, &cfg, &Pose::identity(), &mut rng);
        let n = map.len() as f64;
        assert!((n - 50_000.0).abs() < 5_000.0, "{n}");
    }
}
