//! The misregistration field of [`crate::config::Misregistration`]: where each point of the
//! true room lies in a map made on another visit, and the map-consistent truth (the true
//! pose moved the way the map moved where the camera looks).

use maploc_geom::Pose;
use nalgebra::{Matrix3, Point3, Translation3, UnitQuaternion, Vector3};
use rand::Rng;
use rand_chacha::ChaCha8Rng;

use crate::config::Misregistration;
use crate::scene::Scene;

/// One warp term: `amplitude * sin(wave . p + phase)`.
#[derive(Copy, Clone, Debug, PartialEq)]
struct Term {
    amplitude: Vector3<f64>,
    wave: Vector3<f64>,
    phase: f64,
}

/// `d(p) = t0 + (R0 - I)(p - c) + sum_k a_k sin(n_k . p + phi_k)`, WORLD, metres.
#[derive(Clone, Debug, PartialEq)]
pub struct MisregistrationField {
    center: Vector3<f64>,
    t0: Vector3<f64>,
    r0: UnitQuaternion<f64>,
    terms: Vec<Term>,
}

impl MisregistrationField {
    /// Draws the field for `scene` (its shell's centre and half diagonal set the rotation so
    /// that the configured range holds over the whole room).
    pub fn new(cfg: &Misregistration, scene: &Scene, rng: &mut ChaCha8Rng) -> Self {
        let center = scene.shell.center;
        let r_max = scene.shell.half.norm();
        let half_width = 0.5 * (cfg.max_m - cfg.min_m);
        let t0 = random_unit(rng) * (0.5 * (cfg.min_m + cfg.max_m));
        // |(R0 - I) v| = 2 sin(theta / 2) |v_perp| <= theta r_max inside the room.
        let theta = cfg.rigid_share * half_width / r_max;
        let r0 = UnitQuaternion::from_scaled_axis(random_unit(rng) * theta);
        let warp = (1.0 - cfg.rigid_share) * half_width;
        let k = std::f64::consts::TAU / cfg.wavelength_m;
        let terms = (0..cfg.terms)
            .map(|_| Term {
                amplitude: random_unit(rng) * (warp / cfg.terms as f64),
                wave: random_unit(rng) * k,
                phase: rng.random_range(0.0..std::f64::consts::TAU),
            })
            .collect();
        MisregistrationField {
            center,
            t0,
            r0,
            terms,
        }
    }

    /// A purely rigid field: the map is `rigid * world` (for tests and hand checks).
    pub fn rigid_only(rigid: &Pose) -> Self {
        MisregistrationField {
            center: Vector3::zeros(),
            t0: rigid.translation.vector,
            r0: rigid.rotation,
            terms: Vec::new(),
        }
    }

    /// Displacement of the true WORLD point `p` in the map, metres.
    pub fn displacement(&self, p: &Vector3<f64>) -> Vector3<f64> {
        let v = p - self.center;
        let mut d = self.t0 + (self.r0 * v - v);
        for t in &self.terms {
            d += t.amplitude * (t.wave.dot(p) + t.phase).sin();
        }
        d
    }

    /// Where the true WORLD point `p` lies in the (misregistered) map's world.
    pub fn apply(&self, p: &Vector3<f64>) -> Vector3<f64> {
        p + self.displacement(p)
    }

    /// The rigid part: `p -> R0 (p - c) + c + t0`, as a pose (WORLD to map-world).
    pub fn rigid(&self) -> Pose {
        Pose::from_parts(
            Translation3::from(self.center + self.t0 - self.r0 * self.center),
            self.r0,
        )
    }
}

/// The rigid motion `A` minimizing `sum |A p_i - q_i|^2` (Kabsch, no scale), or `None`
/// for fewer than 3 pairs or a degenerate set.
pub fn best_rigid(pairs: &[(Vector3<f64>, Vector3<f64>)]) -> Option<Pose> {
    if pairs.len() < 3 {
        return None;
    }
    let n = pairs.len() as f64;
    let (mut cp, mut cq) = (Vector3::zeros(), Vector3::zeros());
    for (p, q) in pairs {
        cp += p;
        cq += q;
    }
    cp /= n;
    cq /= n;
    let mut h = Matrix3::zeros();
    for (p, q) in pairs {
        h += (q - cq) * (p - cp).transpose();
    }
    let svd = h.svd(true, true);
    let (u, v_t) = (svd.u?, svd.v_t?);
    // Second singular value ~0: the points are collinear, the rotation undetermined.
    if svd.singular_values[1] <= 1e-12 * svd.singular_values[0].max(1e-300) {
        return None;
    }
    let d = (u * v_t).determinant().signum();
    let r = u * Matrix3::from_diagonal(&Vector3::new(1.0, 1.0, d)) * v_t;
    let rot = UnitQuaternion::from_matrix(&r);
    let t = cq - rot * Point3::from(cp).coords;
    Some(Pose::from_parts(Translation3::from(t), rot))
}

pub(crate) fn random_unit(rng: &mut ChaCha8Rng) -> Vector3<f64> {
    loop {
        let v = Vector3::from_fn(|_, _| rng.random_range(-1.0..1.0));
        let n: f64 = v.norm();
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
    fn kabsch_recovers_a_known_rigid_motion() {
        let a = Pose::from_parts(
            Translation3::new(0.3, -0.2, 0.05),
            UnitQuaternion::from_euler_angles(0.1, -0.2, 0.3),
        );
        let pts = [
            Vector3::new(0.0, 0.0, 0.0),
            Vector3::new(1.0, 0.0, 0.0),
            Vector3::new(0.0, 2.0, 0.0),
            Vector3::new(0.0, 0.0, 3.0),
            Vector3::new(1.0, 1.0, 1.0),
        ];
        let pairs: Vec<_> = pts
            .iter()
            .map(|p| (*p, (a * Point3::from(*p)).coords))
            .collect();
        let b = best_rigid(&pairs).unwrap();
        let (dt, dr) = maploc_geom::pose::pose_distance(&a, &b);
        assert!(dt < 1e-12 && dr < 1e-12, "{dt} {dr}");
        let line: Vec<_> = (0..5)
            .map(|k| (Vector3::x() * k as f64, Vector3::x() * k as f64))
            .collect();
        assert!(best_rigid(&line).is_none());
        assert!(best_rigid(&pairs[..2]).is_none());
    }

    #[test]
    fn rigid_part_is_the_field_without_its_warp() {
        let mut rng = ChaCha8Rng::seed_from_u64(4);
        let scene = Scene::build(SceneKind::Room, true, &mut rng);
        let cfg = Misregistration {
            rigid_share: 1.0,
            ..Misregistration::default()
        };
        let f = MisregistrationField::new(&cfg, &scene, &mut rng);
        let m = f.rigid();
        for p in [Vector3::new(0.5, 1.0, 2.0), Vector3::new(5.0, 4.0, 0.0)] {
            assert!((f.apply(&p) - (m * Point3::from(p)).coords).norm() < 1e-12);
        }
    }
}
