//! Depth rendering: ray casting a scene from a camera pose, then the Xtion's artefacts.
//!
//! Rays are cast per pixel through `((u - cx) / fx, (v - cy) / fy, 1)` in CAM (x right, y
//! down, z forward), so the ray parameter at a hit *is* the depth z. Each box is tested in
//! its own axes (slab test); boxes are culled per 16x16 tile by their projected bounding
//! rectangle, which keeps a VGA frame of a furnished room at a few candidates per pixel.
//!
//! Artefacts, in order (all from one seeded RNG stream, in pixel order):
//! 1. mixed ("flying") pixels: a foreground pixel whose 4-neighbour lies on another object
//!    (an occlusion edge, not a slope of the same surface) and is farther by more than
//!    `edge_jump_m` becomes, with `flying_probability`, a point on its own ray at
//!    `z_fg + lambda (z_bg - z_fg)`, `lambda ~ U(0.2, 0.8)`; its index is labelled;
//! 2. dropouts: incidence beyond `grazing_start_deg` drops with a probability rising linearly
//!    to 1 at `grazing_full_deg`, plus `random_dropout` everywhere;
//! 3. disparity noise and quantization (see [`crate::config::DepthNoise`]), then the driver's
//!    depth rounding, then the range limits again.

use maploc_geom::cloud::NAN_POINT;
use maploc_geom::{Intrinsics, Point, PointCloud, Pose};
use nalgebra::{Matrix3, Vector3};
use rand::Rng;
use rand_chacha::ChaCha8Rng;
use rand_distr::StandardNormal;

use crate::config::CameraConfig;
use crate::scene::{Scene, SceneBox};

const TILE: u32 = 16;

/// A box as seen from this frame's camera: CAM ray direction -> box axes, camera centre in
/// box axes.
#[derive(Copy, Clone)]
struct FrameBox {
    m: Matrix3<f64>,
    o: Vector3<f64>,
    half: Vector3<f64>,
}

impl FrameBox {
    fn new(b: &SceneBox, t_world_cam: &Pose) -> FrameBox {
        let rt = b.rotation().transpose();
        FrameBox {
            m: rt * t_world_cam.rotation.to_rotation_matrix().matrix(),
            o: rt * (t_world_cam.translation.vector - b.center),
            half: b.half,
        }
    }

    /// Entry of a ray from outside into the solid: `(t, axis)` of the face hit.
    #[inline]
    fn enter(&self, d: &Vector3<f64>) -> Option<(f64, usize)> {
        let mut t_near = f64::NEG_INFINITY;
        let mut t_far = f64::INFINITY;
        let mut axis = 0;
        for i in 0..3 {
            let (o, h, di) = (self.o[i], self.half[i], d[i]);
            if di.abs() < 1e-15 {
                if o.abs() > h {
                    return None;
                }
                continue;
            }
            let inv = 1.0 / di;
            let (a, b) = ((-h - o) * inv, (h - o) * inv);
            let (lo, hi) = if a < b { (a, b) } else { (b, a) };
            if lo > t_near {
                t_near = lo;
                axis = i;
            }
            t_far = t_far.min(hi);
            if t_near > t_far {
                return None;
            }
        }
        (t_near > 0.0).then_some((t_near, axis))
    }

    /// Exit of a ray from inside the shell: `(t, axis)`.
    #[inline]
    fn exit(&self, d: &Vector3<f64>) -> Option<(f64, usize)> {
        let mut best: Option<(f64, usize)> = None;
        for i in 0..3 {
            let di = d[i];
            if di.abs() < 1e-15 {
                continue;
            }
            let plane = if di > 0.0 {
                self.half[i]
            } else {
                -self.half[i]
            };
            let t = (plane - self.o[i]) / di;
            if t > 0.0 && best.is_none_or(|(bt, _)| t < bt) {
                best = Some((t, i));
            }
        }
        best
    }
}

/// Renders organized CAM-frame clouds; keeps its buffers between frames.
pub struct Renderer {
    width: u32,
    height: u32,
    k: Intrinsics,
    tiles_x: u32,
    tiles_y: u32,
    tile_lists: Vec<Vec<u16>>,
    boxes: Vec<FrameBox>,
    depth: Vec<f32>,
    cos_inc: Vec<f32>,
    /// Which surface each pixel hit: `6 * (solid + 1) + face axis`, shell faces `0..3`.
    surface: Vec<u32>,
    out_depth: Vec<f32>,
}

impl Renderer {
    pub fn new(width: u32, height: u32, k: Intrinsics) -> Renderer {
        let tiles_x = width.div_ceil(TILE);
        let tiles_y = height.div_ceil(TILE);
        let n = (width * height) as usize;
        Renderer {
            width,
            height,
            k,
            tiles_x,
            tiles_y,
            tile_lists: vec![Vec::new(); (tiles_x * tiles_y) as usize],
            boxes: Vec::new(),
            depth: vec![f32::NAN; n],
            cos_inc: vec![0.0; n],
            surface: vec![0; n],
            out_depth: vec![f32::NAN; n],
        }
    }

    #[inline]
    fn ray(&self, u: u32, v: u32) -> Vector3<f64> {
        Vector3::new(
            (u as f64 - self.k.cx) / self.k.fx,
            (v as f64 - self.k.cy) / self.k.fy,
            1.0,
        )
    }

    /// Exact depth (z, metres; NaN = no surface within range) and incidence cosine per pixel.
    fn cast(&mut self, scene: &Scene, t_world_cam: &Pose, min_z: f64, max_z: f64) {
        self.boxes.clear();
        // Clutter after the furniture: its surface ids start at `6 * (solids.len() + 1)`.
        let solids = || scene.solids.iter().chain(&scene.clutter);
        self.boxes
            .extend(solids().map(|b| FrameBox::new(b, t_world_cam)));
        let shell = FrameBox::new(&scene.shell, t_world_cam);
        for l in &mut self.tile_lists {
            l.clear();
        }
        let t_cam_world = t_world_cam.inverse();
        for (idx, b) in solids().enumerate() {
            if let Some((u0, v0, u1, v1)) = self.screen_rect(b, &t_cam_world, max_z) {
                for ty in v0 / TILE..=v1 / TILE {
                    for tx in u0 / TILE..=u1 / TILE {
                        self.tile_lists[(ty * self.tiles_x + tx) as usize].push(idx as u16);
                    }
                }
            }
        }
        for ty in 0..self.tiles_y {
            for tx in 0..self.tiles_x {
                let list = &self.tile_lists[(ty * self.tiles_x + tx) as usize];
                for v in ty * TILE..((ty + 1) * TILE).min(self.height) {
                    for u in tx * TILE..((tx + 1) * TILE).min(self.width) {
                        let d = self.ray(u, v);
                        let mut best = None;
                        for &bi in list {
                            let fb = &self.boxes[bi as usize];
                            let dl = fb.m * d;
                            if let Some((t, axis)) = fb.enter(&dl) {
                                if best.is_none_or(|(bt, _, _, _)| t < bt) {
                                    best = Some((t, axis, dl, 6 * (bi as u32 + 1)));
                                }
                            }
                        }
                        // Solids are inside the shell: any solid hit is in front of it.
                        if best.is_none() {
                            let dl = shell.m * d;
                            best = shell.exit(&dl).map(|(t, a)| (t, a, dl, 0));
                        }
                        let i = (v * self.width + u) as usize;
                        match best {
                            Some((t, axis, dl, id)) if t >= min_z && t <= max_z => {
                                self.depth[i] = t as f32;
                                self.cos_inc[i] = (dl[axis].abs() / dl.norm()) as f32;
                                self.surface[i] = id + axis as u32;
                            }
                            _ => {
                                self.depth[i] = f32::NAN;
                                self.cos_inc[i] = 0.0;
                            }
                        }
                    }
                }
            }
        }
    }

    /// Inclusive pixel rectangle a box can cover, or `None` when it cannot be seen.
    fn screen_rect(
        &self,
        b: &SceneBox,
        t_cam_world: &Pose,
        max_z: f64,
    ) -> Option<(u32, u32, u32, u32)> {
        let corners = b.corners().map(|c| t_cam_world * nalgebra::Point3::from(c));
        let zmin = corners.iter().map(|c| c.z).fold(f64::INFINITY, f64::min);
        let zmax = corners
            .iter()
            .map(|c| c.z)
            .fold(f64::NEG_INFINITY, f64::max);
        if zmax <= 0.0 || zmin > max_z {
            return None;
        }
        let (w, h) = (self.width - 1, self.height - 1);
        if zmin <= 1e-3 {
            // Straddles the camera plane: its projection is unbounded.
            return Some((0, 0, w, h));
        }
        let (mut u0, mut v0, mut u1, mut v1) = (
            f64::INFINITY,
            f64::INFINITY,
            f64::NEG_INFINITY,
            f64::NEG_INFINITY,
        );
        for c in &corners {
            let u = self.k.fx * c.x / c.z + self.k.cx;
            let v = self.k.fy * c.y / c.z + self.k.cy;
            u0 = u0.min(u);
            v0 = v0.min(v);
            u1 = u1.max(u);
            v1 = v1.max(v);
        }
        if u1 < -1.0 || v1 < -1.0 || u0 > w as f64 + 1.0 || v0 > h as f64 + 1.0 {
            return None;
        }
        let clamp = |x: f64, hi: u32| (x.max(0.0) as u32).min(hi);
        Some((
            clamp(u0.floor() - 1.0, w),
            clamp(v0.floor() - 1.0, h),
            clamp(u1.ceil() + 1.0, w),
            clamp(v1.ceil() + 1.0, h),
        ))
    }

    /// Renders one frame into `cloud` (organized, CAM) and the labelled flying-pixel indices
    /// into `flying` (ascending).
    pub fn render(
        &mut self,
        scene: &Scene,
        t_world_cam: &Pose,
        cam: &CameraConfig,
        rng: &mut ChaCha8Rng,
        cloud: &mut PointCloud,
        flying: &mut Vec<u32>,
    ) {
        let (min_z, max_z) = (cam.min_range_m, cam.max_range_m);
        self.cast(scene, t_world_cam, min_z, max_z);
        flying.clear();
        let n = &cam.noise;
        let (w, h) = (self.width as usize, self.height as usize);
        if n.enabled {
            self.out_depth.copy_from_slice(&self.depth);
            self.mix_edges(n.edge_jump_m as f32, n.flying_probability, rng, flying);
            let cos_start = n.grazing_start_deg.to_radians().cos() as f32;
            let cos_full = n.grazing_full_deg.to_radians().cos() as f32;
            let fb = n.focal_baseline_px_m;
            let sigma_d = n.sigma_coeff * fb;
            for i in 0..w * h {
                let z = self.out_depth[i];
                if z.is_nan() {
                    continue;
                }
                let c = self.cos_inc[i];
                let p_drop = if c <= cos_full {
                    1.0
                } else if c < cos_start {
                    ((cos_start - c) / (cos_start - cos_full)) as f64
                } else {
                    0.0
                };
                let u: f64 = rng.random();
                if u < p_drop.max(n.random_dropout) {
                    self.out_depth[i] = f32::NAN;
                    continue;
                }
                let g: f64 = rng.sample(StandardNormal);
                let mut disp = fb / z as f64 + sigma_d * g;
                if n.disparity_step_px > 0.0 {
                    disp = (disp / n.disparity_step_px).round() * n.disparity_step_px;
                }
                let mut zn = if disp > 0.0 { fb / disp } else { f64::INFINITY };
                if n.depth_resolution_m > 0.0 {
                    zn = (zn / n.depth_resolution_m).round() * n.depth_resolution_m;
                }
                self.out_depth[i] = if zn >= min_z && zn <= max_z {
                    zn as f32
                } else {
                    f32::NAN
                };
            }
            // A labelled pixel that then dropped out is no longer in the frame.
            let out = &self.out_depth;
            flying.retain(|&i| !out[i as usize].is_nan());
        } else {
            self.out_depth.copy_from_slice(&self.depth);
        }
        cloud.width = self.width;
        cloud.height = self.height;
        cloud.viewpoint = nalgebra::Isometry3::identity();
        cloud.points.clear();
        for v in 0..self.height {
            for u in 0..self.width {
                let z = self.out_depth[(v * self.width + u) as usize];
                cloud.points.push(if z.is_nan() {
                    NAN_POINT
                } else {
                    let d = self.ray(u, v);
                    Point::new((d.x * z as f64) as f32, (d.y * z as f64) as f32, z)
                });
            }
        }
    }

    /// Indices (row-major, ascending) of the pixels of the last rendered frame that have depth
    /// and lie on `scene.clutter` (`first_clutter = scene.solids.len()`).
    pub fn clutter_pixels(&self, first_clutter: usize, out: &mut Vec<u32>) {
        out.clear();
        let first = 6 * (first_clutter as u32 + 1);
        out.extend(
            (0..self.out_depth.len())
                .filter(|&i| !self.out_depth[i].is_nan() && self.surface[i] >= first)
                .map(|i| i as u32),
        );
    }

    /// Step 1 of the artefacts: mixed pixels at depth edges (reads `depth`, writes
    /// `out_depth`).
    fn mix_edges(&mut self, jump: f32, p: f64, rng: &mut ChaCha8Rng, flying: &mut Vec<u32>) {
        let (w, h) = (self.width as usize, self.height as usize);
        for v in 0..h {
            for u in 0..w {
                let i = v * w + u;
                let z = self.depth[i];
                if z.is_nan() {
                    continue;
                }
                let mut bg = f32::NEG_INFINITY;
                // Faces of one box share `surface / 6`; the shell is one object too.
                let obj = self.surface[i] / 6;
                let mut consider = |j: usize| {
                    let zj = self.depth[j];
                    if zj - z > jump && zj > bg && self.surface[j] / 6 != obj {
                        bg = zj;
                    }
                };
                if u > 0 {
                    consider(i - 1);
                }
                if u + 1 < w {
                    consider(i + 1);
                }
                if v > 0 {
                    consider(i - w);
                }
                if v + 1 < h {
                    consider(i + w);
                }
                if bg.is_finite() && rng.random::<f64>() < p {
                    let lambda: f32 = rng.random_range(0.2..0.8);
                    self.out_depth[i] = z + lambda * (bg - z);
                    flying.push(i as u32);
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::{DepthNoise, SceneKind};
    use crate::scene::FlightArea;
    use nalgebra::{Translation3, UnitQuaternion, Vector2};

    fn empty_room() -> Scene {
        let v = Vector3::zeros();
        Scene {
            kind: SceneKind::Room,
            shell: SceneBox::from_min_max(
                Vector3::new(-2.0, -2.0, -2.0),
                Vector3::new(2.0, 2.0, 2.0),
            ),
            solids: Vec::new(),
            clutter: Vec::new(),
            area: FlightArea {
                center: v,
                half: Vector2::zeros(),
                base_yaw: 0.0,
                line_start: v,
                line_end: v,
                line_yaw: 0.0,
            },
        }
    }

    /// Camera at the origin looking along world +x (optical z = world x).
    fn look_x() -> Pose {
        let r = crate::config::default_t_imu_cam().rotation;
        Pose::from_parts(Translation3::identity(), r)
    }

    #[test]
    fn wall_facing_camera_gives_its_distance_as_depth() {
        let k = Intrinsics::from_fov(64, 48, 1.0, 0.8);
        let mut r = Renderer::new(64, 48, k);
        let cam = CameraConfig {
            noise: DepthNoise::off(),
            ..CameraConfig::default()
        };
        let mut cloud = PointCloud::new();
        let mut fly = Vec::new();
        let mut rng = rand::SeedableRng::seed_from_u64(0);
        r.render(
            &empty_room(),
            &look_x(),
            &cam,
            &mut rng,
            &mut cloud,
            &mut fly,
        );
        // The principal-point pixel looks straight at the wall x = 2.
        let c = cloud.at(32, 24);
        assert!((c.z - 2.0).abs() < 1e-6 && c.x.abs() < 1e-6 && c.y.abs() < 1e-6);
        // Every pixel lies on the plane z = 2 (the wall fills the view) or further on a
        // side face: z >= 2 is impossible to exceed inside a 4 m cube at this FOV.
        assert!(cloud.points.iter().all(|p| (p.z - 2.0).abs() < 1e-5));
        assert!(fly.is_empty());
    }

    #[test]
    fn box_in_front_occludes_and_makes_labelled_mixed_pixels() {
        let mut scene = empty_room();
        scene.solids.push(SceneBox::from_min_max(
            Vector3::new(1.0, -0.2, -0.2),
            Vector3::new(1.4, 0.2, 0.2),
        ));
        let k = Intrinsics::from_fov(64, 48, 1.0, 0.8);
        let mut r = Renderer::new(64, 48, k);
        let mut cam = CameraConfig::default();
        cam.noise.flying_probability = 1.0;
        cam.noise.random_dropout = 0.0;
        cam.noise.sigma_coeff = 0.0;
        let mut cloud = PointCloud::new();
        let mut fly = Vec::new();
        let mut rng = rand::SeedableRng::seed_from_u64(0);
        let pose =
            look_x() * Pose::from_parts(Translation3::identity(), UnitQuaternion::identity());
        r.render(&scene, &pose, &cam, &mut rng, &mut cloud, &mut fly);
        assert!((cloud.at(32, 24).z - 1.0).abs() < 0.01);
        assert!(!fly.is_empty());
        for &i in &fly {
            let z = cloud.points[i as usize].z;
            assert!(z > 1.0 + 0.15 && z < 2.0 - 0.15, "mixed pixel at z = {z}");
        }
    }

    proptest::proptest! {
        /// The slab test agrees with marching along the ray: a reported entry lies on the
        /// box's surface with the ray outside just before it; a miss never passes inside.
        #[test]
        fn slab_entry_agrees_with_marching(
            cx in -1.0f64..1.0, cy in -1.0f64..1.0, cz in -1.0f64..1.0, yaw in -3.2f64..3.2,
            hx in 0.05f64..0.8, hy in 0.05f64..0.8, hz in 0.05f64..0.8,
            dx in -1.0f64..1.0, dy in -1.0f64..1.0, dz in -1.0f64..1.0,
        ) {
            let b = SceneBox { center: Vector3::new(cx, cy, cz) * 2.0, yaw, half: Vector3::new(hx, hy, hz) };
            // Camera at the world origin, identity attitude: CAM rays are world rays.
            let o = Vector3::new(0.0, 0.0, 0.0);
            proptest::prop_assume!(!b.contains(&o, -1e-6));
            let d = Vector3::new(dx, dy, dz);
            proptest::prop_assume!(d.norm() > 0.1);
            let fb = FrameBox::new(&b, &Pose::identity());
            match fb.enter(&(fb.m * d)) {
                Some((t, axis)) => {
                    let q = b.to_local(&(o + d * t));
                    proptest::prop_assert!((q[axis].abs() - b.half[axis]).abs() < 1e-9);
                    proptest::prop_assert!((0..3).all(|i| q[i].abs() <= b.half[i] + 1e-9));
                    proptest::prop_assert!(!b.contains(&(o + d * (t - 1e-6)), 0.0));
                }
                None => {
                    for k in 0..2000 {
                        let p = o + d * (k as f64 * 0.005);
                        proptest::prop_assert!(!b.contains(&p, 1e-9), "missed but inside at {}", k);
                    }
                }
            }
        }

        /// From inside, the exit lies on the shell and everything before it is inside.
        #[test]
        fn shell_exit_is_on_the_shell(
            ox in -0.9f64..0.9, oy in -0.9f64..0.9, oz in -0.9f64..0.9, yaw in -3.2f64..3.2,
            dx in -1.0f64..1.0, dy in -1.0f64..1.0, dz in -1.0f64..1.0,
        ) {
            let b = SceneBox { center: Vector3::new(0.3, -0.2, 0.1), yaw, half: Vector3::new(3.0, 2.0, 1.5) };
            let o = b.center + b.rotation() * Vector3::new(ox * 3.0, oy * 2.0, oz * 1.5);
            let d = Vector3::new(dx, dy, dz);
            proptest::prop_assume!(d.norm() > 0.1);
            let cam = Pose::from_parts(Translation3::from(o), UnitQuaternion::identity());
            let fb = FrameBox::new(&b, &cam);
            let (t, axis) = fb.exit(&(fb.m * d)).expect("a ray from inside always exits");
            let q = b.to_local(&(o + d * t));
            proptest::prop_assert!((q[axis].abs() - b.half[axis]).abs() < 1e-9);
            proptest::prop_assert!(b.contains(&(o + d * (t * 0.999)), 0.0));
        }
    }
}
