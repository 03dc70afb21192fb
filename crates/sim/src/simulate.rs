//! Putting it together: scene, map, flight, IMU and frames into a [`SimOutput`].

use maploc_geom::pose::{exp, interpolate_at, pose_distance};
use maploc_geom::{
    CloudFrame, DepthFrame, ImuRecord, MonoTime, PointCloud, Pose, Sequence, StampedPose, Vector6,
};
use maploc_imu::Madgwick;
use nalgebra::{Translation3, UnitQuaternion, Vector3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use crate::clutter::place_clutter;
use crate::config::{Kidnap, SimConfig};
use crate::imu::{AxisMatrices, ImuSynth, TrueBias};
use crate::misregistration::{best_rigid, MisregistrationField};
use crate::render::Renderer;
use crate::scene::Scene;
use crate::surface::sample_map_displaced;
use crate::trajectory::Trajectory;
use crate::SimError;

/// RNG streams, one per purpose (ChaCha8 stream ids).
mod stream {
    pub const SCENE: u64 = 1;
    pub const MAP: u64 = 2;
    pub const DEPTH: u64 = 3;
    pub const IMU: u64 = 4;
    pub const ORIGIN: u64 = 5;
    pub const MISREGISTRATION: u64 = 6;
    pub const CLUTTER: u64 = 7;
    pub const EXTRINSIC: u64 = 8;
    pub const IMU_AXES: u64 = 9;
}

/// The pose jump a kidnap injected.
#[derive(Copy, Clone, Debug, PartialEq)]
pub struct KidnapJump {
    /// Stamp (sequence clock) of the first IMU sample after the jump.
    pub t: MonoTime,
    /// WORLD rigid motion applied on the left from then on: `T_world_imu = J * flight`.
    pub j_world: Pose,
    /// Size of the jump of `T_map_imu` at that instant: metres, radians.
    pub translation_m: f64,
    pub rotation_rad: f64,
}

/// Everything one simulation produces.
#[derive(Clone, Debug, PartialEq)]
pub struct SimOutput {
    /// Frames (organized clouds in CAM), IMU records (orientation from our Madgwick), the
    /// origin (perturbed when `origin_error` is set), the calibration rest recording and the
    /// ground truth `t_map_imu` at every IMU stamp.
    pub sequence: Sequence,
    /// The prior map, MAP frame, unorganized.
    pub map: PointCloud,
    /// Per frame: indices (row-major, ascending) of the labelled mixed pixels still present.
    pub flying_pixels: Vec<Vec<u32>>,
    /// Per frame: indices (row-major, ascending) of the pixels on clutter (objects the map
    /// lacks; empty without `clutter`).
    pub clutter_pixels: Vec<Vec<u32>>,
    /// The map-consistent truth at every IMU stamp: the true `t_map_imu` moved the way the
    /// misregistered map moved where the camera looks (`t_map_world * A * t_world_imu`, `A`
    /// the rigid motion that best maps each frame's true static points to their places in
    /// the map, interpolated between frames). Equal to the ground truth without
    /// `map.misregistration`. What a localizer can at best achieve against this map.
    pub map_consistent_truth: Vec<StampedPose>,
    /// The misregistration field (WORLD), when the map has one.
    pub misregistration: Option<MisregistrationField>,
    /// The true `T_imu_cam` the frames were rendered with (`config.t_imu_cam` unless
    /// `extrinsic_error`).
    pub true_t_imu_cam: Pose,
    /// The IMU's scale-factor and misalignment matrices (identity without `imu.axis_errors`).
    pub imu_axes: AxisMatrices,
    /// Biases contained in each sequence IMU sample (same stamps).
    pub true_biases: Vec<TrueBias>,
    /// Biases of each calibration sample (calibration clock).
    pub calibration_biases: Vec<TrueBias>,
    /// The true `t_map_imu` at the first IMU sample (`origin.txt` is the map-consistent one,
    /// perturbed when `origin_error` is set).
    pub true_origin: Pose,
    pub t_map_world: Pose,
    /// Gravity in MAP, m/s^2 (not `-z` when the map is tilted).
    pub gravity_map: Vector3<f64>,
    /// True render time of each frame on the sequence clock (stamp minus the camera offset).
    pub frame_render_times: Vec<MonoTime>,
    /// Nanoseconds added to every true time to make the earliest stamp zero.
    pub clock_shift: i64,
    pub kidnap: Option<KidnapJump>,
    /// The scene and flight, for tests and plots.
    pub scene: Scene,
    pub trajectory: Trajectory,
    /// The configuration this was made from.
    pub config: SimConfig,
}

impl SimOutput {
    /// Frame `i` as the depth camera delivers it: `u16` millimetres, 0 = no depth, with the
    /// intrinsics in use (what `maploc_cloud::projection::project_depth` turns back into the
    /// frame's cloud, to the millimetre). `None` past the last frame.
    pub fn depth_frame(&self, i: usize) -> Option<DepthFrame> {
        let f = self.sequence.frames.get(i)?;
        let data = f
            .cloud
            .points
            .iter()
            .map(|p| {
                if p.z.is_finite() {
                    (p.z * 1000.0).round().clamp(1.0, u16::MAX as f32) as u16
                } else {
                    0
                }
            })
            .collect();
        Some(DepthFrame {
            t: f.t,
            width: f.cloud.width,
            height: f.cloud.height,
            data,
            scale_m: 0.001,
            intrinsics: self.config.camera.intrinsics(),
        })
    }
}

fn rng_for(seed: u64, stream: u64) -> ChaCha8Rng {
    let mut r = ChaCha8Rng::seed_from_u64(seed);
    r.set_stream(stream);
    r
}

/// Runs the simulation. See the crate docs for frames and time.
pub fn simulate(cfg: &SimConfig) -> Result<SimOutput, SimError> {
    simulate_with_progress(cfg, |_, _| {})
}

/// [`simulate`], calling `progress(frames_done, frames_total)` after each rendered frame.
pub fn simulate_with_progress(
    cfg: &SimConfig,
    mut progress: impl FnMut(usize, usize),
) -> Result<SimOutput, SimError> {
    cfg.validate()?;
    let scene = Scene::build(
        cfg.scene,
        cfg.scene_variation,
        &mut rng_for(cfg.seed, stream::SCENE),
    );
    let mut scene = scene;
    let mut trajectory = Trajectory::new(cfg.trajectory, scene.area);
    let true_t_imu_cam = match &cfg.extrinsic_error {
        None => cfg.t_imu_cam,
        Some(e) => {
            cfg.t_imu_cam
                * random_perturbation(
                    &mut rng_for(cfg.seed, stream::EXTRINSIC),
                    e.translation_m,
                    e.rotation_deg,
                )
        }
    };
    if let Some(c) = &cfg.clutter {
        scene.clutter = place_clutter(
            &scene,
            &trajectory,
            &true_t_imu_cam,
            &cfg.camera,
            cfg.duration_s,
            c,
            &mut rng_for(cfg.seed, stream::CLUTTER),
        );
    }
    if let Some(k) = &cfg.kidnap {
        trajectory.jump = Some((k.t_s, choose_jump(&scene, &trajectory, k, cfg.duration_s)?));
    }
    let t_map_world = cfg.t_map_world();
    let field = cfg.map.misregistration.as_ref().map(|m| {
        MisregistrationField::new(m, &scene, &mut rng_for(cfg.seed, stream::MISREGISTRATION))
    });
    let map = sample_map_displaced(
        &scene,
        &cfg.map,
        &t_map_world,
        field.as_ref(),
        &mut rng_for(cfg.seed, stream::MAP),
    );

    // True times, ns.
    let imu_dt = (1e9 / cfg.imu.rate_hz).round() as i64;
    let n_imu = (cfg.duration_s * 1e9) as i64 / imu_dt + 1;
    let cam_dt = 1e9 / cfg.camera.rate_hz;
    let first_frame = (cfg.camera.first_frame_s * 1e9).round() as i64;
    let duration_ns = (cfg.duration_s * 1e9).round() as i64;
    let render_times: Vec<i64> = (0..)
        .map(|j| first_frame + (j as f64 * cam_dt).round() as i64)
        .take_while(|&t| t <= duration_ns)
        .collect();
    let offset = (cfg.true_camera_delay_s() * 1e9).round() as i64;
    let earliest = render_times.first().map_or(0, |&t| t + offset).min(0);
    let shift = -earliest;

    // IMU: the rest recording, then the flight, one bias process and one filter throughout.
    let mut rng_imu = rng_for(cfg.seed, stream::IMU);
    let mut synth = ImuSynth::new(&cfg.imu, &mut rng_imu)
        .with_axis_errors(&mut rng_for(cfg.seed, stream::IMU_AXES));
    let imu_axes = *synth.axes();
    let mut ahrs = Madgwick::new(cfg.imu.madgwick);
    let g = cfg.imu.gravity_mps2;
    let mag_every = cfg.imu.mag_every as i64;
    let n_cal = (cfg.imu.calibration_s * cfg.imu.rate_hz).round() as i64;
    let start = trajectory.flight(0.0);
    let mut calibration = Vec::with_capacity(n_cal as usize);
    let mut calibration_biases = Vec::with_capacity(n_cal as usize);
    let rest_force = start.specific_force(g);
    for k in 0..n_cal {
        let t = MonoTime(k * imu_dt);
        let (s, b) = synth.measure(
            t,
            &rest_force,
            &Vector3::zeros(),
            &start.rotation,
            k % mag_every == 0,
            &mut rng_imu,
        );
        // The filter runs on one continuous clock: the rest recording ends one period
        // before the flight's first sample.
        let filt = maploc_geom::ImuSample {
            t: MonoTime((k - n_cal) * imu_dt),
            ..s
        };
        let orientation = ahrs.update(&filt);
        calibration.push(ImuRecord {
            sample: s,
            orientation,
        });
        calibration_biases.push(b);
    }
    let mut imu = Vec::with_capacity(n_imu as usize);
    let mut true_biases = Vec::with_capacity(n_imu as usize);
    let mut ground_truth = Vec::with_capacity(n_imu as usize);
    let mut kidnap = None;
    for k in 0..n_imu {
        let tau_ns = k * imu_dt;
        let tau = tau_ns as f64 * 1e-9;
        let m = trajectory.flight(tau);
        let truth = trajectory.pose(tau);
        let stamp = MonoTime(tau_ns + shift);
        let (s, b) = synth.measure(
            stamp,
            &m.specific_force(g),
            &m.omega_body,
            &truth.rotation,
            k % mag_every == 0,
            &mut rng_imu,
        );
        let filt = maploc_geom::ImuSample {
            t: MonoTime(tau_ns),
            ..s
        };
        let orientation = ahrs.update(&filt);
        imu.push(ImuRecord {
            sample: s,
            orientation,
        });
        true_biases.push(b);
        let t_map_imu = t_map_world * truth;
        if let (Some((tj, j)), None) = (trajectory.jump, &kidnap) {
            if tau >= tj {
                let before = t_map_world * m.pose();
                let (dt, dr) = pose_distance(&before, &t_map_imu);
                kidnap = Some(KidnapJump {
                    t: stamp,
                    j_world: j,
                    translation_m: dt,
                    rotation_rad: dr,
                });
            }
        }
        ground_truth.push(StampedPose {
            t: stamp,
            pose: t_map_imu,
        });
    }

    // Frames.
    let mut rng_depth = rng_for(cfg.seed, stream::DEPTH);
    let cam = &cfg.camera;
    let mut renderer = Renderer::new(cam.width, cam.height, cam.intrinsics());
    let mut frames = Vec::with_capacity(render_times.len());
    let mut flying_pixels = Vec::with_capacity(render_times.len());
    let mut clutter_pixels = Vec::with_capacity(render_times.len());
    // Per frame with enough static points: (render stamp, A in WORLD).
    let mut map_motion: Vec<StampedPose> = Vec::new();
    let total = render_times.len();
    for (j, &tau_ns) in render_times.iter().enumerate() {
        let t_world_cam = trajectory.pose(tau_ns as f64 * 1e-9) * true_t_imu_cam;
        let mut cloud = PointCloud::with_capacity((cam.width * cam.height) as usize);
        let mut flying = Vec::new();
        renderer.render(
            &scene,
            &t_world_cam,
            cam,
            &mut rng_depth,
            &mut cloud,
            &mut flying,
        );
        let mut on_clutter = Vec::new();
        if !scene.clutter.is_empty() {
            renderer.clutter_pixels(scene.solids.len(), &mut on_clutter);
        }
        if let Some(f) = &field {
            if let Some(a) = frame_map_motion(f, &cloud, &on_clutter, &t_world_cam) {
                map_motion.push(StampedPose {
                    t: MonoTime(tau_ns + shift),
                    pose: a,
                });
            }
        }
        frames.push(CloudFrame {
            t: MonoTime(tau_ns + offset + shift),
            cloud,
        });
        flying_pixels.push(flying);
        clutter_pixels.push(on_clutter);
        progress(j + 1, total);
    }

    let map_consistent_truth = match &field {
        None => ground_truth.clone(),
        Some(f) => map_consistent(&ground_truth, &map_motion, &f.rigid(), &t_map_world),
    };
    let true_origin = t_map_world * trajectory.pose(0.0);
    let map_origin = map_consistent_truth.first().map_or(true_origin, |p| p.pose);
    let origin = match &cfg.origin_error {
        None => map_origin,
        Some(e) => {
            map_origin
                * random_perturbation(
                    &mut rng_for(cfg.seed, stream::ORIGIN),
                    e.translation_m,
                    e.rotation_deg,
                )
        }
    };
    Ok(SimOutput {
        sequence: Sequence {
            frames,
            imu,
            origin,
            calibration,
            ground_truth,
        },
        map,
        flying_pixels,
        clutter_pixels,
        map_consistent_truth,
        misregistration: field,
        true_t_imu_cam,
        imu_axes,
        true_biases,
        calibration_biases,
        true_origin,
        t_map_world,
        gravity_map: t_map_world.rotation * Vector3::new(0.0, 0.0, -g),
        frame_render_times: render_times.iter().map(|&t| MonoTime(t + shift)).collect(),
        clock_shift: shift,
        kidnap,
        scene,
        trajectory,
        config: cfg.clone(),
    })
}

/// `exp(rot, trans)`: a rotation of `rotation_deg` and a translation of `translation_m`, in
/// random directions (rotation drawn first).
fn random_perturbation(rng: &mut ChaCha8Rng, translation_m: f64, rotation_deg: f64) -> Pose {
    let rot = random_unit(rng) * rotation_deg.to_radians();
    let tr = random_unit(rng) * translation_m;
    exp(&Vector6::new(rot.x, rot.y, rot.z, tr.x, tr.y, tr.z))
}

/// Fewest static points a frame needs to define the map's motion where it looks.
const MIN_MOTION_POINTS: usize = 50;

/// The rigid motion (WORLD) that best maps the frame's true static points (every other
/// valid pixel not on clutter) to where the misregistered map has them.
fn frame_map_motion(
    field: &MisregistrationField,
    cloud: &PointCloud,
    on_clutter: &[u32],
    t_world_cam: &Pose,
) -> Option<Pose> {
    let mut clutter = on_clutter.iter().peekable();
    let mut pairs = Vec::new();
    for (i, p) in cloud.points.iter().enumerate() {
        while clutter.next_if(|&&c| (c as usize) < i).is_some() {}
        let is_clutter = clutter.peek().is_some_and(|&&c| c as usize == i);
        if i % 2 != 0 || is_clutter || !p.z.is_finite() {
            continue;
        }
        let w = (t_world_cam * nalgebra::Point3::new(p.x as f64, p.y as f64, p.z as f64)).coords;
        pairs.push((w, field.apply(&w)));
    }
    if pairs.len() < MIN_MOTION_POINTS {
        return None;
    }
    best_rigid(&pairs)
}

/// The ground truth moved by the map's motion where the camera looks, interpolated between
/// frames (held before the first and after the last; the field's rigid part when no frame
/// saw enough).
fn map_consistent(
    truth: &[StampedPose],
    motion: &[StampedPose],
    rigid: &Pose,
    t_map_world: &Pose,
) -> Vec<StampedPose> {
    let t_world_map = t_map_world.inverse();
    truth
        .iter()
        .map(|g| {
            let a = match (motion.first(), motion.last()) {
                (Some(f), _) if g.t <= f.t => f.pose,
                (_, Some(l)) if g.t >= l.t => l.pose,
                (Some(_), Some(_)) => interpolate_at(motion, g.t).unwrap_or(*rigid),
                _ => *rigid,
            };
            StampedPose {
                t: g.t,
                pose: t_map_world * a * t_world_map * g.pose,
            }
        })
        .collect()
}

fn random_unit(rng: &mut ChaCha8Rng) -> Vector3<f64> {
    loop {
        let v = Vector3::from_fn(|_, _| rng.random_range(-1.0..1.0));
        let n: f64 = v.norm();
        if n > 1e-3 && n <= 1.0 {
            return v / n;
        }
    }
}

/// The rig's clearance to any surface along the kidnapped flight, metres.
const JUMP_CLEARANCE_M: f64 = 0.3;

/// Picks the first candidate jump (a turn about the vertical through the flight area's
/// centre, then a horizontal shift) that is big enough and keeps the rest of the flight clear.
fn choose_jump(
    scene: &Scene,
    tr: &Trajectory,
    k: &Kidnap,
    duration: f64,
) -> Result<Pose, SimError> {
    let c = scene.area.center;
    let yaws = [
        180.0, 150.0, -150.0, 120.0, -120.0, 90.0, -90.0, 60.0, -60.0, 45.0, -45.0, 35.0, -35.0,
    ];
    let shifts = [
        (0.0, 0.0),
        (0.6, 0.0),
        (-0.6, 0.0),
        (0.0, 0.6),
        (0.0, -0.6),
        (0.6, 0.6),
        (-0.6, -0.6),
    ];
    let at = tr.flight(k.t_s).pose();
    for &(sx, sy) in &shifts {
        for &yaw in &yaws {
            let yaw: f64 = yaw;
            if yaw.abs() < k.min_rotation_deg {
                continue;
            }
            let j = Pose::from_parts(
                Translation3::new(c.x + sx, c.y + sy, 0.0),
                UnitQuaternion::from_euler_angles(0.0, 0.0, yaw.to_radians()),
            ) * Pose::from_parts(
                Translation3::new(-c.x, -c.y, 0.0),
                UnitQuaternion::identity(),
            );
            let (dt, _) = pose_distance(&at, &(j * at));
            if dt < k.min_translation_m {
                continue;
            }
            let steps = ((duration - k.t_s) / 0.05).ceil() as usize;
            let clear = (0..=steps).all(|i| {
                let t = (k.t_s + i as f64 * 0.05).min(duration);
                let p = j * tr.flight(t).pose();
                scene.clearance(&p.translation.vector) >= JUMP_CLEARANCE_M
            });
            if clear {
                return Ok(j);
            }
        }
    }
    Err(SimError::Kidnap {
        t_s: k.t_s,
        why: format!(
            "no candidate jump of at least {} m / {} deg keeps the rest of the flight {} m clear \
             of the scene; lower the minimums or pick another time",
            k.min_translation_m, k.min_rotation_deg, JUMP_CLEARANCE_M
        ),
    })
}
