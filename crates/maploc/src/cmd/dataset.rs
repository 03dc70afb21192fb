//! What `maploc import` and `maploc map build` share: choosing a public dataset's frames and
//! making its world level (MAP z up), so a sequence imported from it and a map built from it
//! are in the same MAP frame.

use std::path::Path;

use anyhow::{bail, Context};
use clap::{Args, ValueEnum};
use maploc_formats::dataset::{self, Dataset, Layout};
use maploc_geom::Pose;
use nalgebra::{UnitQuaternion, Vector3};

#[derive(Copy, Clone, Debug, PartialEq, Eq, ValueEnum)]
pub enum LayoutArg {
    /// Microsoft's 7-Scenes, one seq-NN/ folder.
    #[value(name = "7scenes")]
    SevenScenes,
    /// The 3DMatch-style split: depth/, pose/, camera-intrinsics.txt.
    Split,
    /// TUM RGB-D: depth.txt, depth/, groundtruth.txt.
    Tum,
    /// Open3D's Redwood layout: trajectory.log, camera_primesense.json, depth/.
    Redwood,
}

impl From<LayoutArg> for Layout {
    fn from(l: LayoutArg) -> Layout {
        match l {
            LayoutArg::SevenScenes => Layout::SevenScenes,
            LayoutArg::Split => Layout::Split,
            LayoutArg::Tum => Layout::Tum,
            LayoutArg::Redwood => Layout::Redwood,
        }
    }
}

/// Where gravity points in the dataset's world.
#[derive(Copy, Clone, Debug, PartialEq)]
pub enum GravityArg {
    /// A direction in WORLD (pointing down).
    World(Vector3<f64>),
    /// The first selected camera's +y (optical "down"): the camera was held level.
    FirstCamera,
}

fn parse_gravity(s: &str) -> Result<GravityArg, String> {
    if s == "first-camera" {
        return Ok(GravityArg::FirstCamera);
    }
    let v: Vec<f64> = s
        .split(',')
        .map(|t| t.trim().parse::<f64>())
        .collect::<Result<_, _>>()
        .map_err(|_| {
            format!("{s:?}: expected X,Y,Z (the dataset's world, pointing down) or first-camera")
        })?;
    match v.as_slice() {
        [x, y, z] if Vector3::new(*x, *y, *z).norm() > 1e-9 && v.iter().all(|c| c.is_finite()) => {
            Ok(GravityArg::World(Vector3::new(*x, *y, *z).normalize()))
        }
        _ => Err(format!(
            "{s:?}: expected X,Y,Z, three numbers not all zero, or first-camera"
        )),
    }
}

/// A dataset folder and which of its frames to use.
#[derive(Args, Debug, Clone)]
pub struct DatasetArgs {
    /// Dataset layout (default: detected from the folder's files).
    #[arg(long, value_enum)]
    pub layout: Option<LayoutArg>,
    /// First frame number to use (the dataset's numbering: 7-Scenes/split frame-NNNNNN,
    /// Redwood NNNNN, TUM the line of depth.txt from 0).
    #[arg(long)]
    pub first: Option<u64>,
    /// Last frame number to use (inclusive).
    #[arg(long)]
    pub last: Option<u64>,
    /// Use every STEP-th frame of the range.
    #[arg(long, default_value_t = 1, value_parser = clap::value_parser!(u64).range(1..))]
    pub step: u64,
    /// Gravity in the dataset's world, to make MAP level: X,Y,Z (pointing down) or
    /// first-camera. Default: the dataset's gravity-direction.txt, else its accelerometer.
    #[arg(long, value_name = "X,Y,Z|first-camera", value_parser = parse_gravity)]
    pub gravity: Option<GravityArg>,
}

/// A dataset's selected frames in a level MAP.
pub struct LevelDataset {
    pub dataset: Dataset,
    /// `R_map_world`: the smallest rotation taking the dataset's gravity to MAP -z.
    pub r_map_world: UnitQuaternion<f64>,
    /// Where the gravity direction came from, for the reports.
    pub gravity_source: String,
}

impl LevelDataset {
    /// `T_map_cam` of frame `i`.
    pub fn t_map_cam(&self, i: usize) -> Pose {
        Pose::from_parts(Default::default(), self.r_map_world) * self.dataset.frames[i].t_world_cam
    }
}

/// Opens `dir`, keeps the selected frames and finds the levelling rotation.
pub fn open_level(dir: &Path, args: &DatasetArgs) -> anyhow::Result<LevelDataset> {
    let layout = match args.layout {
        Some(l) => l.into(),
        None => Layout::detect(dir)?,
    };
    let mut dataset = dataset::open(dir, layout)
        .with_context(|| format!("reading the {} dataset {}", layout.name(), dir.display()))?;
    let total = dataset.frames.len();
    dataset.select(args.first, args.last, args.step as usize);
    if dataset.frames.len() < 2 {
        bail!(
            "{}: {} of its {total} frames are in --first {:?} --last {:?} --step {}: at least 2 \
             are needed",
            dir.display(),
            dataset.frames.len(),
            args.first,
            args.last,
            args.step
        );
    }
    let (g, gravity_source) = gravity_world(&dataset, args.gravity)?;
    let r_map_world = UnitQuaternion::rotation_between(&g, &-Vector3::z()).unwrap_or_else(|| {
        // Gravity along +z exactly: turn over about x.
        UnitQuaternion::from_axis_angle(&Vector3::x_axis(), std::f64::consts::PI)
    });
    Ok(LevelDataset {
        dataset,
        r_map_world,
        gravity_source,
    })
}

/// The gravity direction in WORLD and where it came from.
fn gravity_world(d: &Dataset, given: Option<GravityArg>) -> anyhow::Result<(Vector3<f64>, String)> {
    match given {
        Some(GravityArg::World(g)) => return Ok((g, format!("--gravity {},{},{}", g.x, g.y, g.z))),
        Some(GravityArg::FirstCamera) => {
            let g = d.frames[0].t_world_cam.rotation * Vector3::y();
            return Ok((
                g,
                format!("--gravity first-camera (frame {}'s +y)", d.frames[0].id),
            ));
        }
        None => {}
    }
    if let Some((g, source)) = &d.gravity_world {
        return Ok((*g, source.clone()));
    }
    // The accelerometer reads the specific force, -gravity, in CAM axes: turned into WORLD
    // with the pose of the nearest frame and averaged over the selected frames' span.
    let (t0, t1) = (d.frames[0].t, d.frames[d.frames.len() - 1].t);
    let mut sum = Vector3::zeros();
    let mut n = 0;
    for (t, a) in d
        .accelerometer
        .iter()
        .filter(|(t, _)| (t0..=t1).contains(t))
    {
        let i = d
            .frames
            .partition_point(|f| f.t < *t)
            .min(d.frames.len() - 1);
        if a.norm() > 1e-6 {
            sum -= d.frames[i].t_world_cam.rotation * a.normalize();
            n += 1;
        }
    }
    if n > 0 && sum.norm() > 1e-6 {
        return Ok((
            sum.normalize(),
            format!("accelerometer.txt ({n} samples over the selected frames)"),
        ));
    }
    bail!(
        "{}: the {} dataset states no gravity direction (no gravity-direction.txt, no \
         accelerometer samples over the selected frames): give --gravity X,Y,Z (its world, \
         pointing down) or --gravity first-camera",
        d.dir.display(),
        d.layout.name()
    )
}
