//! Scenes: a room shell (the inside of a box: floor, ceiling, walls) and solid furniture
//! boxes, each a box rotated about the vertical only. All coordinates are WORLD: gravity
//! aligned, ENU (x east, y north, z up), metres, the floor at z = 0.
//!
//! Ray casting is analytic (slab test in each box's own axes); surface sampling walks each
//! face on a grid and keeps the parts that are visible from free space.

use nalgebra::{Matrix3, Vector2, Vector3};
use rand::Rng;
use rand_chacha::ChaCha8Rng;

use crate::config::SceneKind;

/// A box rotated by `yaw` about world z: `world = center + Rz(yaw) * local`, with
/// `|local_i| <= half_i`.
#[derive(Copy, Clone, Debug, PartialEq)]
pub struct SceneBox {
    pub center: Vector3<f64>,
    pub yaw: f64,
    pub half: Vector3<f64>,
}

impl SceneBox {
    /// An axis-aligned box from its minimum and maximum corners.
    pub fn from_min_max(min: Vector3<f64>, max: Vector3<f64>) -> SceneBox {
        SceneBox {
            center: (min + max) * 0.5,
            yaw: 0.0,
            half: (max - min) * 0.5,
        }
    }

    /// `Rz(yaw)`: box axes in world.
    pub fn rotation(&self) -> Matrix3<f64> {
        let (s, c) = self.yaw.sin_cos();
        Matrix3::new(c, -s, 0.0, s, c, 0.0, 0.0, 0.0, 1.0)
    }

    /// World point in box coordinates.
    pub fn to_local(&self, p: &Vector3<f64>) -> Vector3<f64> {
        self.rotation().transpose() * (p - self.center)
    }

    /// Strictly inside, by more than `eps`.
    pub fn contains(&self, p: &Vector3<f64>, eps: f64) -> bool {
        let q = self.to_local(p);
        (0..3).all(|i| q[i].abs() < self.half[i] - eps)
    }

    /// Distance from an outside point to the box (0 inside).
    pub fn distance_outside(&self, p: &Vector3<f64>) -> f64 {
        let q = self.to_local(p);
        Vector3::from_fn(|i, _| (q[i].abs() - self.half[i]).max(0.0)).norm()
    }

    /// The 8 corners in world.
    pub fn corners(&self) -> [Vector3<f64>; 8] {
        let r = self.rotation();
        std::array::from_fn(|k| {
            let s = |bit: usize| if k & bit == 0 { -1.0 } else { 1.0 };
            self.center
                + r * Vector3::new(s(1) * self.half.x, s(2) * self.half.y, s(4) * self.half.z)
        })
    }
}

/// Where flights happen: a free rectangle, a height and the direction cameras look.
#[derive(Copy, Clone, Debug, PartialEq)]
pub struct FlightArea {
    /// Centre of the free region at flight height.
    pub center: Vector3<f64>,
    /// Half sizes of the free rectangle along world x and y (clear of furniture with margin).
    pub half: Vector2<f64>,
    /// Yaw at which the camera faces the most structure, rad (0 = looking along +x).
    pub base_yaw: f64,
    /// Straight thesis path: start and end points, and the yaw held along it.
    pub line_start: Vector3<f64>,
    pub line_end: Vector3<f64>,
    pub line_yaw: f64,
}

/// A scene: the inside of `shell` is free space, `solids` are furniture, `clutter` are
/// objects rendered in the frames but absent from the map ([`crate::config::Clutter`]).
#[derive(Clone, Debug, PartialEq)]
pub struct Scene {
    pub kind: SceneKind,
    pub shell: SceneBox,
    pub solids: Vec<SceneBox>,
    pub clutter: Vec<SceneBox>,
    pub area: FlightArea,
}

impl Scene {
    /// Builds the scene. With `vary`, sizes and placements are drawn from `rng`; without, the
    /// nominal scene.
    pub fn build(kind: SceneKind, vary: bool, rng: &mut ChaCha8Rng) -> Scene {
        let mut v = Variation { rng, on: vary };
        match kind {
            SceneKind::Room => room(&mut v),
            SceneKind::Corridor => corridor(&mut v),
        }
    }

    /// Distance from a point to the nearest surface (negative inside furniture or outside
    /// the shell).
    pub fn clearance(&self, p: &Vector3<f64>) -> f64 {
        let q = self.shell.to_local(p);
        let mut d = (0..3)
            .map(|i| self.shell.half[i] - q[i].abs())
            .fold(f64::INFINITY, f64::min);
        for b in self.solids.iter().chain(&self.clutter) {
            if b.contains(p, 0.0) {
                let q = b.to_local(p);
                let depth = (0..3)
                    .map(|i| b.half[i] - q[i].abs())
                    .fold(f64::INFINITY, f64::min);
                return -depth;
            }
            d = d.min(b.distance_outside(p));
        }
        d
    }
}

/// Draws within `[lo, hi]` when variation is on, else the midpoint.
struct Variation<'a> {
    rng: &'a mut ChaCha8Rng,
    on: bool,
}

impl Variation<'_> {
    fn pick(&mut self, lo: f64, hi: f64) -> f64 {
        if self.on {
            self.rng.random_range(lo..=hi)
        } else {
            0.5 * (lo + hi)
        }
    }
}

/// A wall's frame: local x along the wall, local y into the room, z up.
#[derive(Copy, Clone)]
struct Wall {
    origin: Vector2<f64>,
    yaw: f64,
}

impl Wall {
    /// Places a box given in wall coordinates: `along` from the wall's origin, `out` from the
    /// wall, bottom at `z0`, size `(w along, d out, h up)`, extra yaw `dyaw`.
    #[allow(clippy::too_many_arguments)]
    fn place(&self, along: f64, out: f64, z0: f64, w: f64, d: f64, h: f64, dyaw: f64) -> SceneBox {
        let (s, c) = self.yaw.sin_cos();
        let local = Vector2::new(along, out);
        let xy = self.origin + Vector2::new(c * local.x - s * local.y, s * local.x + c * local.y);
        SceneBox {
            center: Vector3::new(xy.x, xy.y, z0 + h / 2.0),
            yaw: self.yaw + dyaw,
            half: Vector3::new(w / 2.0, d / 2.0, h / 2.0),
        }
    }
}

/// A table against a wall: top slab and four legs. `along` is the table's centre.
fn table(wall: &Wall, along: f64, gap: f64, w: f64, d: f64, h: f64, out: &mut Vec<SceneBox>) {
    let top = 0.04;
    let leg = 0.05;
    out.push(wall.place(along, gap + d / 2.0, h - top, w, d, top, 0.0));
    for (sx, sy) in [(-1.0, -1.0), (1.0, -1.0), (-1.0, 1.0), (1.0, 1.0)] {
        let a = along + sx * (w / 2.0 - leg);
        let o = gap + d / 2.0 + sy * (d / 2.0 - leg);
        out.push(wall.place(a, o, 0.0, leg, leg, h - top, 0.0));
    }
}

/// A shelf unit against a wall: back, two sides, a top and `boards` shelves (open front).
fn shelf(wall: &Wall, along: f64, w: f64, d: f64, h: f64, boards: u32, out: &mut Vec<SceneBox>) {
    let t = 0.02;
    out.push(wall.place(along, t / 2.0, 0.0, w, t, h, 0.0));
    for sx in [-1.0, 1.0] {
        out.push(wall.place(along + sx * (w - t) / 2.0, d / 2.0, 0.0, t, d, h, 0.0));
    }
    for k in 0..=boards {
        let z = if k == boards {
            h - t
        } else {
            0.1 + k as f64 * (h - 0.1) / boards as f64
        };
        out.push(wall.place(along, d / 2.0, z, w - 2.0 * t, d - t, t, 0.0));
    }
}

/// The furnished room: about 6 x 4.6 x 2.7 m, furniture within 0.9 m of the walls so the
/// middle is free to fly.
fn room(v: &mut Variation) -> Scene {
    let l = v.pick(5.6, 6.8);
    let w = v.pick(4.3, 5.0);
    let h = v.pick(2.5, 2.9);
    let shell = SceneBox::from_min_max(Vector3::zeros(), Vector3::new(l, w, h));
    let south = Wall {
        origin: Vector2::new(0.0, 0.0),
        yaw: 0.0,
    };
    let north = Wall {
        origin: Vector2::new(l, w),
        yaw: std::f64::consts::PI,
    };
    let west = Wall {
        origin: Vector2::new(0.0, w),
        yaw: -std::f64::consts::FRAC_PI_2,
    };
    let east = Wall {
        origin: Vector2::new(l, 0.0),
        yaw: std::f64::consts::FRAC_PI_2,
    };
    let mut s = Vec::new();

    // North wall (faced by most flights): a tall shelf, a desk with boxes on it, floor boxes.
    let shelf_w = v.pick(1.4, 2.0);
    shelf(
        &north,
        v.pick(1.2, 1.6),
        shelf_w,
        0.38,
        v.pick(1.7, 2.0),
        4,
        &mut s,
    );
    let desk_w = v.pick(1.2, 1.6);
    let desk_along = l - v.pick(1.6, 2.2);
    let desk_h = v.pick(0.72, 0.78);
    table(&north, desk_along, 0.05, desk_w, 0.7, desk_h, &mut s);
    let bx = v.pick(0.25, 0.4);
    s.push(north.place(
        desk_along - 0.2,
        0.3,
        desk_h,
        bx,
        bx,
        v.pick(0.2, 0.35),
        v.pick(-0.3, 0.3),
    ));
    let fb = v.pick(0.4, 0.6);
    s.push(north.place(
        l / 2.0 + v.pick(-0.2, 0.3),
        fb / 2.0 + 0.1,
        0.0,
        fb,
        fb,
        fb,
        v.pick(-0.4, 0.4),
    ));
    s.push(north.place(
        l / 2.0 + 0.7,
        0.25,
        0.0,
        0.35,
        0.35,
        0.35,
        v.pick(-0.5, 0.5),
    ));

    // South wall: a long table and a stack of boxes, a cabinet.
    let tw = v.pick(1.6, 2.2);
    let t_along = v.pick(1.4, 2.0);
    table(&south, t_along, 0.05, tw, 0.8, 0.75, &mut s);
    s.push(south.place(t_along + 0.3, 0.4, 0.75, 0.5, 0.4, 0.3, v.pick(-0.3, 0.3)));
    let stack = l - v.pick(1.3, 1.8);
    s.push(south.place(stack, 0.35, 0.0, 0.6, 0.6, 0.5, 0.0));
    s.push(south.place(stack + 0.05, 0.35, 0.5, 0.45, 0.45, 0.4, v.pick(-0.5, 0.5)));
    s.push(south.place(
        l / 2.0 + v.pick(-0.3, 0.3),
        0.25,
        0.0,
        0.9,
        0.45,
        v.pick(0.8, 1.1),
        0.0,
    ));

    // West and east walls: a shelf, a cabinet, boxes.
    shelf(
        &west,
        w / 2.0 + v.pick(-0.6, 0.6),
        v.pick(1.0, 1.4),
        0.35,
        v.pick(1.2, 1.8),
        3,
        &mut s,
    );
    s.push(east.place(
        w / 2.0 + v.pick(-0.8, -0.4),
        0.3,
        0.0,
        0.8,
        0.55,
        v.pick(0.9, 1.2),
        0.0,
    ));
    s.push(east.place(
        w / 2.0 + v.pick(0.4, 0.9),
        0.35,
        0.0,
        0.5,
        0.5,
        0.5,
        v.pick(-0.6, 0.6),
    ));

    let area = FlightArea {
        center: Vector3::new(l / 2.0, w / 2.0, 1.2),
        half: Vector2::new(l / 2.0 - 1.3, w / 2.0 - 1.3),
        base_yaw: std::f64::consts::FRAC_PI_2,
        line_start: Vector3::new(l / 2.0 - 1.25, w - 2.4, 1.2),
        line_end: Vector3::new(l / 2.0 + 1.25, w - 2.4, 1.2),
        line_yaw: std::f64::consts::FRAC_PI_2,
    };
    Scene {
        kind: SceneKind::Room,
        shell,
        solids: s,
        clutter: Vec::new(),
        area,
    }
}

/// A 30 m corridor of flat walls, about 2 m wide: every visible surface is parallel to its
/// axis, so translation along it is unobservable to ICP.
fn corridor(v: &mut Variation) -> Scene {
    let l = 30.0;
    let w = v.pick(1.8, 2.2);
    let h = v.pick(2.5, 2.8);
    let shell = SceneBox::from_min_max(Vector3::zeros(), Vector3::new(l, w, h));
    let area = FlightArea {
        center: Vector3::new(l / 2.0, w / 2.0, 1.2),
        half: Vector2::new(8.0, w / 2.0 - 0.55),
        base_yaw: 0.0,
        line_start: Vector3::new(10.0, w / 2.0, 1.2),
        line_end: Vector3::new(12.5, w / 2.0, 1.2),
        line_yaw: 0.0,
    };
    Scene {
        kind: SceneKind::Corridor,
        shell,
        solids: Vec::new(),
        clutter: Vec::new(),
        area,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    #[test]
    fn room_furniture_stays_inside_and_leaves_the_middle_free() {
        for seed in 0..20 {
            let mut rng = ChaCha8Rng::seed_from_u64(seed);
            let s = Scene::build(SceneKind::Room, true, &mut rng);
            for b in &s.solids {
                for c in b.corners() {
                    let q = s.shell.to_local(&c);
                    assert!(
                        (0..3).all(|i| q[i].abs() <= s.shell.half[i] + 1e-9),
                        "seed {seed}"
                    );
                }
            }
            let a = s.area;
            for (sx, sy) in [
                (-1.0, -1.0),
                (1.0, -1.0),
                (-1.0, 1.0),
                (1.0, 1.0),
                (0.0, 0.0),
            ] {
                let p = a.center + Vector3::new(sx * a.half.x, sy * a.half.y, 0.0);
                assert!(s.clearance(&p) > 0.35, "seed {seed}: corner {p:?}");
            }
        }
    }

    #[test]
    fn clearance_and_containment_of_a_rotated_box() {
        let b = SceneBox {
            center: Vector3::new(1.0, 1.0, 0.5),
            yaw: std::f64::consts::FRAC_PI_4,
            half: Vector3::new(0.5, 0.1, 0.5),
        };
        // Along the box's own x axis (world diagonal) it extends 0.5 m.
        let diag = Vector3::new(1.0, 1.0, 0.0).normalize();
        assert!(b.contains(&(b.center + diag * 0.45), 0.0));
        assert!(!b.contains(&(b.center + diag * 0.55), 0.0));
        let p = b.center + diag * 0.8;
        assert!((b.distance_outside(&p) - 0.3).abs() < 1e-12);
    }
}
