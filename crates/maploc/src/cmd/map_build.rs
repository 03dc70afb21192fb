//! `maploc map build OUT.pcd`: a prior map fused from posed depth frames — a dataset folder
//! (the importer's readers and levelling, so it shares MAP with `maploc import`) or a sequence
//! with a TUM trajectory of its IMU or camera. Each frame is filtered as `[frame]` does before
//! registration (its depth range from `[camera.depth_range]` for datasets, NaN and the edge
//! filter), moved into MAP, and binned into voxels; a voxel is kept when points of at least
//! `--min-frames` frames fell into it (one frame's flying pixels and moving objects are not),
//! as the centroid of its points moved onto the locally fitted surface
//! ([`VoxelFusion::surface`]). Writes OUT.pcd and the `map prepare` sidecar, so replay loads
//! the map as is.

use std::collections::HashMap;
use std::path::{Path, PathBuf};

use anyhow::{bail, Context};
use clap::{Args, ValueEnum};
use maploc_cloud::filters::{remove_nan, EdgeFilter, FilterChainParams};
use maploc_formats::depth_png::DepthImage;
use maploc_formats::pcd::{Encoding, PcdWriter};
use maploc_formats::sequence::{DepthCamera, SequenceIndex};
use maploc_formats::tum::read_tum;
use maploc_geom::{MonoTime, Point, PointCloud, Pose};
use nalgebra::{Matrix3, SymmetricEigen, Vector3};

use super::dataset::{open_level, DatasetArgs};
use super::map::EncodingArg;
use crate::config::map::{PreparedMap, PreparedStep, SIDECAR_FORMAT};
use crate::config::Config;

#[derive(Copy, Clone, Debug, PartialEq, Eq, ValueEnum)]
pub enum TrajectoryOf {
    /// `t_map_imu` (a sequence's groundtruth.txt, maploc's own estimate); composed with
    /// [camera.t_imu_cam].
    Imu,
    /// `t_map_cam` of the optical frame (mocap of the camera, a SLAM run).
    Camera,
}

#[derive(Args, Debug)]
pub struct BuildArgs {
    /// The map to write (PCD); its sidecar OUT.prepared.toml is written beside it.
    pub output: PathBuf,
    /// A dataset folder (7-Scenes seq-NN/, split, TUM RGB-D, Redwood) with its poses.
    #[arg(long, conflicts_with_all = ["sequence", "trajectory"], required_unless_present = "sequence")]
    pub dataset: Option<PathBuf>,
    #[command(flatten)]
    pub frames: DatasetArgs,
    /// A sequence folder (sequence_<n>/) whose frames are fused (all of them, in MAP as the
    /// trajectory has it: the dataset options do not apply).
    #[arg(long, conflicts_with_all = ["layout", "first", "last", "step", "gravity"])]
    pub sequence: Option<PathBuf>,
    /// TUM trajectory of the sequence's poses, seconds on the sequence clock (default: its
    /// groundtruth.txt), interpolated at each frame; frames outside it are skipped.
    #[arg(long)]
    pub trajectory: Option<PathBuf>,
    /// Whose poses the trajectory holds.
    #[arg(long = "trajectory-of", value_enum, default_value = "imu")]
    pub trajectory_of: TrajectoryOf,
    /// Voxel edge, metres.
    #[arg(long, default_value_t = 0.02)]
    pub voxel: f32,
    /// Frames that must see a voxel for it to be kept.
    #[arg(long = "min-frames", default_value_t = 2, value_parser = clap::value_parser!(u32).range(1..))]
    pub min_frames: u32,
    /// Configuration file: [frame.edge], [camera.depth_range], [camera.t_imu_cam] and
    /// [camera] time_offset.
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// PCD encoding of OUT.
    #[arg(long, value_enum, default_value = "binary")]
    pub encoding: EncodingArg,
    /// Also write each point's surface normal (PCL's normal_x normal_y normal_z, turned towards
    /// the cameras that saw it; NaN at edges and corners). replay estimates its own.
    #[arg(long)]
    pub normals: bool,
}

/// Point sums per voxel, with how many frames contributed.
pub struct VoxelFusion {
    leaf: f32,
    cells: HashMap<(i32, i32, i32), Cell>,
    frame: u32,
    points_in: usize,
}

#[derive(Default)]
struct Cell {
    sum: [f64; 3],
    /// Sum of the camera centres of the frames that saw the cell (to turn its normal).
    views: [f64; 3],
    points: u32,
    frames: u32,
    last_frame: u32,
}

/// The fused map: points and, per point, the surface normal (NaN where there is none).
pub struct FusedMap {
    pub cloud: PointCloud,
    pub normals: Vec<Point>,
}

impl VoxelFusion {
    pub fn new(leaf: f32) -> Self {
        VoxelFusion {
            leaf,
            cells: HashMap::new(),
            frame: 0,
            points_in: 0,
        }
    }

    /// Adds one frame's finite points, `t_map_cam` applied.
    pub fn add_frame(&mut self, cam_points: &[Point], t_map_cam: &Pose) {
        self.frame += 1;
        let t: nalgebra::Isometry3<f32> = nalgebra::convert(*t_map_cam);
        let inv = 1.0 / self.leaf;
        let centre = t_map_cam.translation.vector;
        for p in cam_points {
            let q = t.transform_point(p);
            let key = (
                (q.x * inv).floor() as i32,
                (q.y * inv).floor() as i32,
                (q.z * inv).floor() as i32,
            );
            let c = self.cells.entry(key).or_default();
            c.sum[0] += q.x as f64;
            c.sum[1] += q.y as f64;
            c.sum[2] += q.z as f64;
            c.points += 1;
            if c.last_frame != self.frame {
                c.last_frame = self.frame;
                c.frames += 1;
                for (v, x) in c.views.iter_mut().zip(centre.iter()) {
                    *v += x;
                }
            }
        }
        self.points_in += cam_points.len();
    }

    pub fn points_in(&self) -> usize {
        self.points_in
    }

    fn centroid(c: &Cell) -> Vector3<f64> {
        Vector3::new(c.sum[0], c.sum[1], c.sum[2]) / c.points as f64
    }

    /// The map: one point per voxel seen by at least `min_frames` frames, in a stable order.
    ///
    /// Depth noise grows as z^2 (1-3 cm at 2-3 m) and spreads a surface over a slab of voxels
    /// whose centroids lie off it. Each centroid is therefore moved onto the plane fitted to
    /// its neighbourhood ([`SURFACE_RADIUS`] voxels), the neighbours weighted by their point
    /// counts, which peak on the surface; where the neighbourhood is not planar (edges,
    /// corners, clutter) the centroid stays. The moved points are then binned again, one
    /// averaged point per voxel, so the slab collapses into one layer. The fitted plane's
    /// normal, turned towards the mean camera centre of the frames that saw the voxel, is the
    /// point's normal.
    pub fn surface(&self, min_frames: u32) -> FusedMap {
        let kept = |c: &&Cell| c.frames >= min_frames;
        let r = SURFACE_RADIUS;
        let mut moved: HashMap<(i32, i32, i32), Moved> = HashMap::new();
        for (&(x, y, z), cell) in self.cells.iter().filter(|(_, c)| kept(c)) {
            let mut w_sum = 0.0;
            let mut mean = Vector3::zeros();
            let mut neighbours = Vec::with_capacity(((2 * r + 1) as usize).pow(3));
            for dx in -r..=r {
                for dy in -r..=r {
                    for dz in -r..=r {
                        if let Some(c) = self.cells.get(&(x + dx, y + dy, z + dz)).filter(kept) {
                            let w = c.points as f64;
                            let p = Self::centroid(c);
                            w_sum += w;
                            mean += w * p;
                            neighbours.push((w, p));
                        }
                    }
                }
            }
            mean /= w_sum;
            let mut cov = Matrix3::zeros();
            for (w, p) in &neighbours {
                let d = p - mean;
                cov += *w * d * d.transpose();
            }
            let eig = SymmetricEigen::new(cov / w_sum);
            let mut order = [0, 1, 2];
            order.sort_by(|&a, &b| eig.eigenvalues[a].total_cmp(&eig.eigenvalues[b]));
            let (thin, mid) = (eig.eigenvalues[order[0]], eig.eigenvalues[order[1]]);
            let p = Self::centroid(cell);
            let (p, normal) = if neighbours.len() >= 6 && thin < PLANAR_RATIO * mid {
                let n = eig.eigenvectors.column(order[0]).into_owned();
                let view = Vector3::from(cell.views) / cell.frames as f64;
                let n = if n.dot(&(view - p)) < 0.0 { -n } else { n };
                (p - n * n.dot(&(p - mean)), Some(n))
            } else {
                (p, None)
            };
            let inv = 1.0 / self.leaf as f64;
            let key = (
                (p.x * inv).floor() as i32,
                (p.y * inv).floor() as i32,
                (p.z * inv).floor() as i32,
            );
            let e = moved.entry(key).or_default();
            e.sum += p;
            e.points += 1;
            if let Some(n) = normal {
                e.normal += n;
            }
        }
        let mut keys: Vec<&(i32, i32, i32)> = moved.keys().collect();
        keys.sort();
        let f32_point = |v: Vector3<f64>| Point::new(v.x as f32, v.y as f32, v.z as f32);
        let (points, normals) = keys
            .into_iter()
            .map(|k| {
                let m = &moved[k];
                let normal = m
                    .normal
                    .try_normalize(1e-9)
                    .map_or(Point::new(f32::NAN, f32::NAN, f32::NAN), f32_point);
                (f32_point(m.sum / m.points as f64), normal)
            })
            .unzip();
        FusedMap {
            cloud: PointCloud::from_points(points),
            normals,
        }
    }
}

/// Points binned again after the surface step.
#[derive(Default)]
struct Moved {
    sum: Vector3<f64>,
    points: u32,
    normal: Vector3<f64>,
}

/// Voxels on each side of a voxel in its surface fit (2: a 5-voxel cube, 10 cm at 2 cm).
const SURFACE_RADIUS: i32 = 2;

/// A neighbourhood is planar when its thinnest spread is below this fraction of the middle
/// one (variances).
const PLANAR_RATIO: f64 = 0.3;

/// Keeps the finite, non-edge points of an organized CAM frame.
fn frame_points(edge: &mut Option<EdgeFilter>, cloud: &PointCloud, out: &mut PointCloud) {
    match edge {
        Some(f) => {
            f.apply_and_remove_nan(cloud, out);
        }
        None => {
            remove_nan(cloud, out);
        }
    }
}

pub fn run(args: &BuildArgs) -> anyhow::Result<()> {
    if !(args.voxel.is_finite() && args.voxel > 0.0) {
        bail!("--voxel {}: the voxel edge must be > 0 metres", args.voxel);
    }
    let cfg = match &args.config {
        Some(p) => Config::load(p)?,
        None => Config::default(),
    };
    let mut edge = cfg.frame.chain.edge.map(EdgeFilter::new);
    let mut fusion = VoxelFusion::new(args.voxel);
    let mut kept = PointCloud::new();
    let mut cloud = PointCloud::new();
    let (source, frames_used, skipped) = if let Some(dir) = &args.dataset {
        let level = open_level(dir, &args.frames)?;
        let d = &level.dataset;
        let mut image = DepthImage::default();
        let mut camera: Option<DepthCamera> = None;
        for i in 0..d.frames.len() {
            d.read_depth(i, &mut image)?;
            let cam = camera.get_or_insert_with(|| {
                let mut c = DepthCamera::new(image.width, image.height, d.intrinsics);
                c.depth_unit_m = d.depth_unit_m;
                c.depth_min_m = cfg.camera.depth_range.min_m;
                c.depth_max_m = cfg.camera.depth_range.max_m;
                c
            });
            if (image.width, image.height) != (cam.width, cam.height) {
                bail!(
                    "frame {} ({}): {}x{} pixels, the first frame has {}x{}",
                    d.frames[i].id,
                    d.frames[i].depth.display(),
                    image.width,
                    image.height,
                    cam.width,
                    cam.height
                );
            }
            cam.project_into(&mut image, &mut cloud);
            frame_points(&mut edge, &cloud, &mut kept);
            fusion.add_frame(&kept.points, &level.t_map_cam(i));
        }
        let source = format!(
            "{} dataset {} frames {}..{} step {}, MAP levelled from {}",
            d.layout.name(),
            dir.display(),
            d.frames[0].id,
            d.frames[d.frames.len() - 1].id,
            args.frames.step,
            level.gravity_source
        );
        (source, d.frames.len(), 0)
    } else {
        let dir = args
            .sequence
            .as_ref()
            .context("give --dataset DIR or --sequence DIR")?;
        let mut index = SequenceIndex::open_dir(dir)
            .with_context(|| format!("reading the sequence {}", dir.display()))?;
        let traj_path = args
            .trajectory
            .clone()
            .unwrap_or_else(|| dir.join(maploc_formats::sequence::files::GROUND_TRUTH));
        let traj = read_tum(&traj_path)
            .with_context(|| format!("reading the trajectory {}", traj_path.display()))?;
        let t_imu_cam = cfg.camera.t_imu_cam();
        // A frame's pose is the trajectory's at its capture time ([camera] time_offset).
        let offset_ns = cfg.camera.rig().time_offset_nanos();
        let (mut used, mut skipped) = (0, 0);
        for i in 0..index.frames.len() {
            let t = MonoTime(index.frames[i].t.nanos() + offset_ns);
            let Some(pose) = maploc_geom::pose::interpolate_at(&traj, t) else {
                skipped += 1;
                continue;
            };
            let t_map_cam = match args.trajectory_of {
                TrajectoryOf::Imu => pose * t_imu_cam,
                TrajectoryOf::Camera => pose,
            };
            index.load_frame(i, &mut cloud)?;
            frame_points(&mut edge, &cloud, &mut kept);
            fusion.add_frame(&kept.points, &t_map_cam);
            used += 1;
        }
        if used == 0 {
            bail!(
                "{}: none of the sequence's {} frames is within the trajectory's time span",
                traj_path.display(),
                index.frames.len()
            );
        }
        let source = format!(
            "sequence {} with {} ({:?} poses)",
            dir.display(),
            traj_path.display(),
            args.trajectory_of
        );
        (source, used, skipped)
    };
    let fused = fusion.surface(args.min_frames);
    let map = &fused.cloud;
    if map.is_empty() {
        bail!(
            "no voxel of {} m was seen by {} frames: lower --min-frames or check the poses",
            args.voxel,
            args.min_frames
        );
    }
    write_map(&args.output, &fused, &fusion, args, &source)?;
    println!(
        "fused {frames_used} frames ({skipped} outside the trajectory skipped), {} points into \
         {} voxels of {} m seen by >= {} frames",
        fusion.points_in(),
        map.len(),
        args.voxel,
        args.min_frames
    );
    println!("from {source}");
    println!(
        "wrote {} and its .prepared.toml sidecar",
        args.output.display()
    );
    Ok(())
}

fn write_map(
    path: &Path,
    fused: &FusedMap,
    fusion: &VoxelFusion,
    args: &BuildArgs,
    source: &str,
) -> anyhow::Result<()> {
    if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir).with_context(|| format!("cannot create {}", dir.display()))?;
    }
    let encoding = Encoding::from(args.encoding);
    let map = &fused.cloud;
    let mut writer = PcdWriter::new();
    if args.normals {
        writer.write_with_normals(path, map, &fused.normals, encoding)
    } else {
        writer.write(path, map, encoding)
    }
    .context("cannot write the map")?;
    let map_bytes = std::fs::metadata(path)
        .with_context(|| format!("cannot stat {}", path.display()))?
        .len();
    PreparedMap {
        format: SIDECAR_FORMAT,
        maploc_version: env!("CARGO_PKG_VERSION").into(),
        input: format!("map build: {source}"),
        input_points: fusion.points_in(),
        points: map.len(),
        map_bytes,
        encoding: encoding.keyword().into(),
        steps: vec![PreparedStep {
            step: format!(
                "fuse (voxel {} m, >= {} frames)",
                args.voxel, args.min_frames
            ),
            points_in: fusion.points_in(),
            points_out: map.len(),
        }],
        chain: FilterChainParams {
            edge: None,
            voxel_leaf_m: Some(args.voxel),
            sor: None,
            ror: None,
        },
    }
    .write(path)?;
    super::map::keep_index(path);
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use maploc_geom::StampedPose;
    use nalgebra::Translation3;

    /// A noisy floor patch (z = 0) seen from above: 1 cm noise along z.
    fn floor(seed: u32) -> Vec<Point> {
        let mut state = seed.wrapping_mul(2654435761).max(1);
        let mut noise = || {
            // Sum of uniforms: about Gaussian, sigma ~ 1 cm.
            (0..4)
                .map(|_| {
                    state ^= state << 13;
                    state ^= state >> 17;
                    state ^= state << 5;
                    state as f32 / u32::MAX as f32 - 0.5
                })
                .sum::<f32>()
                * 0.017
        };
        let mut pts = Vec::new();
        for i in 0..60 {
            for j in 0..60 {
                pts.push(Point::new(
                    i as f32 * 0.005,
                    j as f32 * 0.005,
                    1.0 + noise(),
                ));
            }
        }
        pts
    }

    #[test]
    fn noisy_surfaces_collapse_onto_their_plane() {
        let mut f = VoxelFusion::new(0.02);
        let t_map_cam = Pose::from_parts(Translation3::new(0.0, 0.0, -1.0), Default::default());
        for k in 0..5 {
            f.add_frame(&floor(k + 1), &t_map_cam);
        }
        assert_eq!(f.points_in(), 5 * 3600);
        let FusedMap {
            cloud: map,
            normals,
        } = f.surface(2);
        // The floor's normals point towards the camera, at MAP z = -1.
        let up = normals.iter().filter(|n| (n.z + 1.0).abs() < 0.01).count();
        assert!(up > map.len() * 9 / 10, "{up} of {}", map.len());
        let mut z: Vec<f32> = map.points.iter().map(|p| p.z.abs()).collect();
        z.sort_by(f32::total_cmp);
        // The raw points spread +-2 cm; the map's median is a fraction of a millimetre.
        assert!(z[z.len() / 2] < 1e-3, "{}", z[z.len() / 2]);
        // One layer: about one point per 2 cm cell of the 30 cm square.
        assert!(map.len() < 2 * 16 * 16, "{}", map.len());
    }

    #[test]
    fn a_voxel_seen_by_one_frame_only_is_dropped() {
        let mut f = VoxelFusion::new(0.1);
        let at = |x: f32| vec![Point::new(x, 0.05, 0.05)];
        f.add_frame(&[at(0.05), at(0.05)].concat(), &Pose::identity());
        f.add_frame(&[at(0.05), at(0.55)].concat(), &Pose::identity());
        assert_eq!(f.surface(2).cloud.len(), 1);
        assert_eq!(f.surface(1).cloud.len(), 2);
        assert_eq!(f.surface(3).cloud.len(), 0);
        // A lone voxel has no surface around it: no normal.
        assert!(f.surface(2).normals[0].x.is_nan());
    }

    #[test]
    fn trajectory_poses_are_interpolated_and_not_extrapolated() {
        let traj: Vec<StampedPose> = [0.0, 1.0]
            .iter()
            .map(|&x| StampedPose {
                t: MonoTime::from_secs_f64(x),
                pose: Pose::from_parts(Translation3::new(x, 0.0, 0.0), Default::default()),
            })
            .collect();
        let p = maploc_geom::pose::interpolate_at(&traj, MonoTime::from_secs_f64(0.25)).unwrap();
        assert!((p.translation.x - 0.25).abs() < 1e-12);
        assert!(maploc_geom::pose::interpolate_at(&traj, MonoTime::from_secs_f64(1.0)).is_some());
        assert!(maploc_geom::pose::interpolate_at(&traj, MonoTime::from_secs_f64(1.5)).is_none());
        assert!(maploc_geom::pose::interpolate_at(&traj, MonoTime::from_secs_f64(-0.1)).is_none());
    }
}
