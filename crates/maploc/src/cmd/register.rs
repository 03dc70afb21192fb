//! `maploc register --source FRAME.pcd --target MAP.pcd`: one ICP registration, for tuning.
//! Prints the transform `T_target_source` (maps source points into the target frame) and the
//! diagnostics; `--json` prints them as JSON with per-stage times.
//!
//! `--method p2p` is PCL's `IterativeClosestPoint` with PCL's defaults (10 iterations,
//! unbounded correspondence distance) unless `--max-iter` / `--max-corr` say otherwise;
//! `--method p2plane` (default) is maploc's robust point-to-plane with its defaults, except
//! that the total correction is not bounded (no `Diverged` from `max_correction`).
//! `--voxel` filters the source only (maps are prepared once with `maploc map prepare`).

use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::{bail, Context};
use clap::{Args, ValueEnum};
use maploc_cloud::filters::{remove_nan, VoxelGrid};
use maploc_formats::pcd::read_pcd;
use maploc_geom::pose::from_rows_3x4;
use maploc_geom::{PointCloud, Pose};
use maploc_register::{Icp, IcpParams, MapIndex, MapIndexParams, RegistrationResult};
use serde::Serialize;

#[derive(Copy, Clone, Debug, PartialEq, Eq, ValueEnum)]
pub enum MethodArg {
    /// PCL-compatible point-to-point (SVD update).
    P2p,
    /// Robust point-to-plane Gauss-Newton (default).
    P2plane,
}

#[derive(Args, Debug)]
pub struct RegisterArgs {
    /// Cloud to move (PCD).
    #[arg(long, value_name = "FRAME.pcd")]
    pub source: PathBuf,
    /// Cloud to align to (PCD).
    #[arg(long, value_name = "MAP.pcd")]
    pub target: PathBuf,
    /// Initial guess: a 4x4 or 3x4 row-major matrix file (whitespace or comma separated).
    #[arg(long, value_name = "INIT.txt")]
    pub init: Option<PathBuf>,
    #[arg(long, value_enum, default_value = "p2plane")]
    pub method: MethodArg,
    /// Maximum iterations.
    #[arg(long, value_name = "N")]
    pub max_iter: Option<u32>,
    /// Maximum (final) correspondence distance, metres.
    #[arg(long, value_name = "M")]
    pub max_corr: Option<f64>,
    /// Voxel-grid leaf applied to the source first, metres.
    #[arg(long, value_name = "M")]
    pub voxel: Option<f32>,
    /// Print JSON instead of text.
    #[arg(long)]
    pub json: bool,
}

#[derive(Serialize)]
struct Times {
    load_source: f64,
    load_target: f64,
    voxel: f64,
    index: f64,
    align: f64,
    total: f64,
}

#[derive(Serialize)]
struct JsonOut<'a> {
    source: String,
    target: String,
    method: &'static str,
    source_points: usize,
    target_points: usize,
    /// Row-major 4x4 `T_target_source`.
    transform: [[f64; 4]; 4],
    iterations: u32,
    /// Runs: 1 plus the ICP's restarts after a poor fit.
    starts: u32,
    stop: &'static str,
    converged: bool,
    fitness: f64,
    correspondences: usize,
    inlier_ratio: f64,
    inlier_rmse: f64,
    /// 6x6, rotation (rad) then translation (m), right perturbation in source axes.
    covariance: [[f64; 6]; 6],
    information: [[f64; 6]; 6],
    degeneracy: &'a maploc_register::Degeneracy,
    times_ms: Times,
}

fn rows<const N: usize>(m: impl Fn(usize, usize) -> f64) -> [[f64; N]; N] {
    std::array::from_fn(|i| std::array::from_fn(|j| m(i, j)))
}

/// Parses a 4x4 or 3x4 row-major matrix (the rotation is projected onto SO(3)).
pub fn parse_matrix(text: &str, name: &str) -> anyhow::Result<Pose> {
    let mut v = Vec::with_capacity(16);
    for (ln, line) in text.lines().enumerate() {
        let line = line.split('#').next().unwrap_or("");
        for tok in line
            .split(|c: char| c.is_whitespace() || c == ',')
            .filter(|t| !t.is_empty())
        {
            let x: f64 = tok
                .parse()
                .with_context(|| format!("{name}:{}: {tok:?} is not a number", ln + 1))?;
            if !x.is_finite() {
                bail!("{name}:{}: {tok:?} is not finite", ln + 1);
            }
            v.push(x);
        }
    }
    match v.len() {
        12 => {}
        16 => {
            let last = &v[12..];
            if (last[0].abs() + last[1].abs() + last[2].abs() + (last[3] - 1.0).abs()) > 1e-6 {
                bail!(
                    "{name}: the last row of a 4x4 rigid transform must be 0 0 0 1, found {last:?}"
                );
            }
        }
        n => bail!("{name}: expected a 4x4 or 3x4 matrix (16 or 12 numbers), found {n} numbers"),
    }
    let m: [f64; 12] = v[..12].try_into().expect("12 numbers");
    let r = nalgebra::Matrix3::new(m[0], m[1], m[2], m[4], m[5], m[6], m[8], m[9], m[10]);
    if (r.determinant() - 1.0).abs() > 0.1 {
        bail!(
            "{name}: the 3x3 block is not close to a rotation (determinant {:.4})",
            r.determinant()
        );
    }
    Ok(from_rows_3x4(&m))
}

fn load(path: &Path, what: &str) -> anyhow::Result<PointCloud> {
    read_pcd(path).with_context(|| format!("reading the {what} cloud {}", path.display()))
}

fn ms(t: Instant) -> f64 {
    t.elapsed().as_secs_f64() * 1e3
}

pub fn run(args: RegisterArgs) -> anyhow::Result<()> {
    let t0 = Instant::now();
    let init = match &args.init {
        Some(p) => {
            let text = std::fs::read_to_string(p)
                .with_context(|| format!("reading the initial guess {}", p.display()))?;
            parse_matrix(&text, &p.display().to_string())?
        }
        None => Pose::identity(),
    };
    let t = Instant::now();
    let raw = load(&args.source, "source")?;
    let load_source = ms(t);
    let t = Instant::now();
    let target = load(&args.target, "target")?;
    let load_target = ms(t);

    let t = Instant::now();
    let source = match args.voxel {
        Some(leaf) => {
            if !(leaf > 0.0 && leaf.is_finite()) {
                bail!("--voxel {leaf}: the leaf must be a positive number of metres");
            }
            let mut finite = PointCloud::new();
            remove_nan(&raw, &mut finite);
            let mut out = PointCloud::new();
            VoxelGrid::new(leaf).apply(&finite, &mut out);
            out
        }
        None => raw,
    };
    let voxel = ms(t);

    let (mut params, map_params, method) = match args.method {
        MethodArg::P2p => (
            IcpParams::pcl_point_to_point(),
            // The k-d tree is all point-to-point uses.
            MapIndexParams {
                grid: None,
                ..MapIndexParams::default()
            },
            "p2p",
        ),
        MethodArg::P2plane => (
            // A tuning tool registers arbitrary pairs: no bound on the total correction and
            // no inlier-ratio verdict (partial overlap is normal there).
            IcpParams {
                max_correction: None,
                min_inlier_ratio: 0.0,
                ..IcpParams::default()
            },
            MapIndexParams::default(),
            "p2plane",
        ),
    };
    if let Some(n) = args.max_iter {
        params.max_iterations = n;
    }
    if let Some(d) = args.max_corr {
        params.max_correspondence_distance = Some(d);
    }
    let mut icp = Icp::new(params).context("registration parameters")?;

    let t = Instant::now();
    // The index stored beside a prepared map holds what point-to-plane uses; p2p's
    // tree-only index is cheaper to build than to check.
    let stored = (map_params == maploc_fusion::real_engines::EngineParams::default().map_index)
        .then(|| crate::map_store::stored_index(&args.target, &target, &map_params))
        .flatten();
    let map = match stored {
        Some(index) => index,
        None => MapIndex::build(&target, &map_params)
            .with_context(|| format!("indexing the target {}", args.target.display()))?,
    };
    let index = ms(t);
    let t = Instant::now();
    let r = icp.align(&map, &source, &init).with_context(|| {
        format!(
            "registering {} to {}",
            args.source.display(),
            args.target.display()
        )
    })?;
    let align = ms(t);
    let times = Times {
        load_source,
        load_target,
        voxel,
        index,
        align,
        total: ms(t0),
    };

    if args.json {
        let h = r.transform.to_homogeneous();
        let out = JsonOut {
            source: args.source.display().to_string(),
            target: args.target.display().to_string(),
            method,
            source_points: source.len(),
            target_points: map.len(),
            transform: rows(|i, j| h[(i, j)]),
            iterations: r.iterations,
            starts: r.starts,
            stop: r.stop.as_str(),
            converged: r.stop.is_converged(),
            fitness: r.fitness,
            correspondences: r.correspondences,
            inlier_ratio: r.inlier_ratio,
            inlier_rmse: r.inlier_rmse,
            covariance: rows(|i, j| r.covariance[(i, j)]),
            information: rows(|i, j| r.information[(i, j)]),
            degeneracy: &r.degeneracy,
            times_ms: times,
        };
        println!("{}", serde_json::to_string_pretty(&out)?);
    } else {
        print_text(&args, method, source.len(), map.len(), &r, &times);
    }
    Ok(())
}

fn print_text(
    args: &RegisterArgs,
    method: &str,
    n_source: usize,
    n_target: usize,
    r: &RegistrationResult,
    t: &Times,
) {
    println!(
        "source {} ({n_source} points) -> target {} ({n_target} points), {method}",
        args.source.display(),
        args.target.display()
    );
    println!("T_target_source:");
    let h = r.transform.to_homogeneous();
    for i in 0..4 {
        println!(
            "  {:12.8} {:12.8} {:12.8} {:12.8}",
            h[(i, 0)],
            h[(i, 1)],
            h[(i, 2)],
            h[(i, 3)]
        );
    }
    let (dt, dr) = maploc_geom::pose::pose_distance(&Pose::identity(), &r.transform);
    println!("  (|t| = {dt:.4} m, rotation {:.3} deg)", dr.to_degrees());
    println!(
        "stop: {} after {} iterations ({}){}",
        r.stop.as_str(),
        r.iterations,
        if r.stop.is_converged() {
            "converged"
        } else {
            "not converged"
        },
        if r.starts > 1 {
            format!(", best of {} starts", r.starts)
        } else {
            String::new()
        }
    );
    println!(
        "fitness (mean squared distance within the gate): {:.6e} m^2",
        r.fitness
    );
    println!(
        "correspondences: {} (inlier ratio {:.3}), inlier rmse {:.4} m",
        r.correspondences, r.inlier_ratio, r.inlier_rmse
    );
    let sd: Vec<String> = (0..6)
        .map(|i| format!("{:.3e}", r.covariance[(i, i)].sqrt()))
        .collect();
    println!("std dev [rx ry rz (rad), tx ty tz (m)]: {}", sd.join(" "));
    let d = &r.degeneracy;
    let w: Vec<String> = d
        .weakest_direction
        .iter()
        .map(|x| format!("{x:.3}"))
        .collect();
    println!(
        "degeneracy: min eigenvalue {:.4e}, condition {:.1}{}, weakest direction [{}]",
        d.min_eigenvalue,
        d.condition_number,
        if d.degenerate { " (DEGENERATE)" } else { "" },
        w.join(" ")
    );
    println!(
        "times (ms): load source {:.1}, load target {:.1}, voxel {:.1}, index {:.1}, align {:.1}, total {:.1}",
        t.load_source, t.load_target, t.voxel, t.index, t.align, t.total
    );
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parses_4x4_and_3x4_and_names_bad_input() {
        let p = parse_matrix("1 0 0 0.5\n0 1 0 0\n0 0 1 0\n0 0 0 1\n", "a.txt").unwrap();
        assert!((p.translation.vector.x - 0.5).abs() < 1e-12);
        let q = parse_matrix("1,0,0,0, 0,1,0,2, 0,0,1,0 # comment", "b.txt").unwrap();
        assert!((q.translation.vector.y - 2.0).abs() < 1e-12);
        let e = parse_matrix("1 0 0\n0 1 x", "c.txt")
            .unwrap_err()
            .to_string();
        assert!(e.contains("c.txt:2") && e.contains("\"x\""), "{e}");
        let e = parse_matrix("1 0 0 0 1 0", "d.txt")
            .unwrap_err()
            .to_string();
        assert!(e.contains("d.txt") && e.contains("found 6 numbers"), "{e}");
        let e = parse_matrix("1 0 0 0\n0 1 0 0\n0 0 1 0\n1 0 0 1", "e.txt")
            .unwrap_err()
            .to_string();
        assert!(e.contains("last row"), "{e}");
        let e = parse_matrix("2 0 0 0 0 2 0 0 0 0 2 0", "f.txt")
            .unwrap_err()
            .to_string();
        assert!(e.contains("not close to a rotation"), "{e}");
        let e = parse_matrix("NaN 0 0 0 0 1 0 0 0 0 1 0", "g.txt")
            .unwrap_err()
            .to_string();
        assert!(e.contains("g.txt:1") && e.contains("not finite"), "{e}");
    }
}
