//! `maploc map ...`: prior-map tools.
//!
//! `maploc map prepare IN.pcd OUT.pcd` filters a raw map once with the `[map]` chain (NaN,
//! voxel grid, SOR, ROR; flags override single steps), prints what each step removed, writes
//! `OUT.pcd` and the sidecar `OUT.pcd.prepared.toml` that marks it as prepared
//! (`config::map::prepared_sidecar`), so `replay`/`run` load it without filtering again.
//! `maploc map build` ([`super::map_build`]) makes a map from posed depth frames. Both, and
//! `maploc map index MAP`, write the map's index beside it (`crate::map_store`).

use std::io::IsTerminal;
use std::path::{Path, PathBuf};
use std::time::Duration;

use anyhow::{bail, Context};
use clap::{Args, Subcommand, ValueEnum};
use indicatif::{ProgressBar, ProgressStyle};
use maploc_cloud::filters::{
    FilterChain, FilterChainParams, RorParams, SorParams, Step, StepReport,
};
use maploc_formats::pcd::{Encoding, PcdReader, PcdWriter};
use maploc_geom::PointCloud;

use crate::config::map::{PreparedMap, PreparedStep, SIDECAR_FORMAT};
use crate::config::Config;

#[derive(Subcommand, Debug)]
pub enum MapCommand {
    /// Filter a raw map once (NaN, voxel, SOR, ROR from [map]; flags override) and mark the
    /// result as prepared.
    Prepare(PrepareArgs),
    /// Fuse posed depth frames (a dataset folder, or a sequence and a trajectory) into a
    /// prepared map: voxel centroids of what several frames saw.
    Build(super::map_build::BuildArgs),
    /// (Re)write the index kept beside a map (MAP.index), which `run`, `replay` and
    /// `register` load instead of indexing at start; `prepare` and `build` write it too.
    Index(IndexArgs),
    /// The map-registered reference of a sequence: each frame registered to the map from its
    /// ground-truth pose (TUM), to score a localizer against the map it is given.
    Reference(super::map_reference::ReferenceArgs),
}

#[derive(Args, Debug)]
pub struct IndexArgs {
    /// The map (PCD) to index.
    pub map: PathBuf,
}

pub fn run(cmd: MapCommand) -> anyhow::Result<()> {
    match cmd {
        MapCommand::Prepare(args) => prepare(&args),
        MapCommand::Build(args) => super::map_build::run(&args),
        MapCommand::Index(args) => store_index(&args.map),
        MapCommand::Reference(args) => super::map_reference::run(&args),
    }
}

/// [`store_index`] after writing a map: the map is there either way, so a failure is a
/// warning (`run` and `replay` then index it at start, or say why they cannot).
pub fn keep_index(map: &Path) {
    if let Err(e) = store_index(map) {
        eprintln!("warning: no index kept beside the map: {e:#}");
    }
}

/// Writes `<map>.index` with the index parameters `run` and `replay` use.
pub fn store_index(map: &Path) -> anyhow::Result<()> {
    let params = maploc_fusion::real_engines::EngineParams::default().map_index;
    let (path, secs) = crate::map_store::write_index(map, &params)?;
    println!("wrote {} (the map indexed in {secs:.2} s)", path.display());
    Ok(())
}

/// A command-line override of one filter step: a value, or `off`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Override<T> {
    Off,
    Set(T),
}

impl<T> Override<T> {
    fn into_option(self) -> Option<T> {
        match self {
            Override::Off => None,
            Override::Set(v) => Some(v),
        }
    }
}

#[derive(Copy, Clone, Debug, ValueEnum)]
pub enum EncodingArg {
    /// Text, one point per line (largest, slowest).
    Ascii,
    /// Packed float32 records.
    Binary,
    /// LZF-compressed, field by field (smallest; PCL's spelling of the name).
    #[value(name = "binary_compressed", alias = "binary-compressed")]
    BinaryCompressed,
}

impl From<EncodingArg> for Encoding {
    fn from(e: EncodingArg) -> Encoding {
        match e {
            EncodingArg::Ascii => Encoding::Ascii,
            EncodingArg::Binary => Encoding::Binary,
            EncodingArg::BinaryCompressed => Encoding::BinaryCompressed,
        }
    }
}

#[derive(Args, Debug)]
pub struct PrepareArgs {
    /// The raw map (PCD: ascii, binary or binary_compressed; any fields, x y z are used).
    pub input: PathBuf,
    /// The prepared map to write; its sidecar OUT.prepared.toml is written beside it.
    pub output: PathBuf,
    /// Voxel grid leaf in metres, or `off`. Overrides [map] voxel_leaf_m.
    #[arg(long, value_name = "M|off", value_parser = parse_voxel)]
    pub voxel: Option<Override<f32>>,
    /// Statistical outlier removal: K neighbours, stddev multiplier MUL; or `off`.
    /// Overrides [map.sor].
    #[arg(long, value_name = "K,MUL|off", value_parser = parse_sor)]
    pub sor: Option<Override<SorParams>>,
    /// Radius outlier removal: radius R metres, N neighbours (the point itself not counted);
    /// or `off`. Overrides [map.ror].
    #[arg(long, value_name = "R,N|off", value_parser = parse_ror)]
    pub ror: Option<Override<RorParams>>,
    /// Configuration file (default: the built-in defaults, which equal the shipped config.toml).
    #[arg(long, value_name = "FILE")]
    pub config: Option<PathBuf>,
    /// PCD encoding of OUT.
    #[arg(long, value_enum, default_value = "binary")]
    pub encoding: EncodingArg,
}

fn parse_voxel(s: &str) -> Result<Override<f32>, String> {
    if s == "off" {
        return Ok(Override::Off);
    }
    match s.parse::<f32>() {
        Ok(v) if v.is_finite() && v > 0.0 => Ok(Override::Set(v)),
        _ => Err(format!("{s:?}: expected a leaf size in metres > 0, or off")),
    }
}

fn pair<'a>(s: &'a str, what: &str) -> Result<(&'a str, &'a str), String> {
    s.split_once(',')
        .map(|(a, b)| (a.trim(), b.trim()))
        .ok_or_else(|| format!("{s:?}: expected {what}, or off"))
}

fn parse_sor(s: &str) -> Result<Override<SorParams>, String> {
    if s == "off" {
        return Ok(Override::Off);
    }
    let what = "K,MUL (e.g. 50,3)";
    let (k, m) = pair(s, what)?;
    match (k.parse::<usize>(), m.parse::<f64>()) {
        (Ok(mean_k), Ok(std_mul)) if mean_k >= 1 && std_mul.is_finite() && std_mul >= 0.0 => {
            Ok(Override::Set(SorParams { mean_k, std_mul }))
        }
        _ => Err(format!(
            "{s:?}: expected {what} with K >= 1 and MUL >= 0, or off"
        )),
    }
}

fn parse_ror(s: &str) -> Result<Override<RorParams>, String> {
    if s == "off" {
        return Ok(Override::Off);
    }
    let what = "R,N (e.g. 0.12,4)";
    let (r, n) = pair(s, what)?;
    match (r.parse::<f32>(), n.parse::<usize>()) {
        (Ok(radius_m), Ok(min_neighbors)) if radius_m.is_finite() && radius_m > 0.0 => {
            Ok(Override::Set(RorParams {
                radius_m,
                min_neighbors,
            }))
        }
        _ => Err(format!("{s:?}: expected {what} with R > 0 metres, or off")),
    }
}

/// The `[map]` chain with the command-line overrides applied.
fn chain_params(args: &PrepareArgs) -> anyhow::Result<FilterChainParams> {
    let config = match &args.config {
        Some(path) => Config::load(path)?,
        None => Config::default(),
    };
    let mut p = config.map.chain;
    if let Some(v) = args.voxel {
        p.voxel_leaf_m = v.into_option();
    }
    if let Some(s) = args.sor {
        p.sor = s.into_option();
    }
    if let Some(r) = args.ror {
        p.ror = r.into_option();
    }
    p.validate().context("invalid map filter chain")?;
    Ok(p)
}

/// Outlier filters should remove a few percent: more than this fraction means the
/// parameters do not suit the map.
const OUTLIER_WARN_FRACTION: f64 = 0.5;
/// A voxel grid is meant to thin the map, so it only warns when it keeps less than 5 %.
const VOXEL_WARN_FRACTION: f64 = 0.95;
/// Maps at least this large get a progress bar (on a terminal).
const PROGRESS_MIN_POINTS: usize = 200_000;

fn prepare(args: &PrepareArgs) -> anyhow::Result<()> {
    let params = chain_params(args)?;
    let encoding = Encoding::from(args.encoding);

    let mut raw = PointCloud::new();
    PcdReader::new()
        .read_into(&args.input, &mut raw)
        .context("cannot load the raw map")?;

    let steps = run_steps(&params, &raw)?;
    let (steps, prepared) = steps;
    print_table(&args.input, &args.output, &params, &steps);
    for s in &steps {
        if let Some(warning) = warning(s, &params) {
            eprintln!("warning: {warning}");
        }
    }
    if prepared.is_empty() {
        bail!(
            "the filter chain removed every point of {}: nothing to write (see the warnings above; relax or turn off the step that emptied it)",
            args.input.display()
        );
    }

    PcdWriter::new()
        .write(&args.output, &prepared, encoding)
        .context("cannot write the prepared map")?;
    let map_bytes = std::fs::metadata(&args.output)
        .with_context(|| format!("cannot stat {}", args.output.display()))?
        .len();
    let sidecar = PreparedMap {
        format: SIDECAR_FORMAT,
        maploc_version: env!("CARGO_PKG_VERSION").into(),
        input: args.input.display().to_string(),
        input_points: raw.len(),
        points: prepared.len(),
        map_bytes,
        encoding: encoding.keyword().into(),
        steps: steps
            .iter()
            .map(|s| PreparedStep {
                step: s.name().into(),
                points_in: s.points_in,
                points_out: s.points_out,
            })
            .collect(),
        chain: params,
    };
    let sidecar_path = sidecar.write(&args.output)?;
    println!(
        "wrote {} ({} points, {encoding}) and {}",
        args.output.display(),
        prepared.len(),
        sidecar_path.display()
    );
    keep_index(&args.output);
    Ok(())
}

/// Runs the chain one step at a time (same result as one `FilterChain::apply`: the steps are
/// sequential), so a progress bar can say which step a large map is in.
fn run_steps(
    params: &FilterChainParams,
    raw: &PointCloud,
) -> anyhow::Result<(Vec<StepReport>, PointCloud)> {
    let none = FilterChainParams {
        edge: None,
        voxel_leaf_m: None,
        sor: None,
        ror: None,
    };
    // NaN removal (and the edge filter, which needs the organized input) come first and
    // together; each later stage runs alone (its own NaN pass then finds nothing).
    let mut stages = vec![(
        "nan",
        FilterChainParams {
            edge: params.edge,
            ..none.clone()
        },
    )];
    if let Some(leaf) = params.voxel_leaf_m {
        stages.push((
            "voxel",
            FilterChainParams {
                voxel_leaf_m: Some(leaf),
                ..none.clone()
            },
        ));
    }
    if let Some(sor) = params.sor {
        stages.push((
            "sor",
            FilterChainParams {
                sor: Some(sor),
                ..none.clone()
            },
        ));
    }
    if let Some(ror) = params.ror {
        stages.push((
            "ror",
            FilterChainParams {
                ror: Some(ror),
                ..none.clone()
            },
        ));
    }

    let bar = if raw.len() >= PROGRESS_MIN_POINTS && std::io::stderr().is_terminal() {
        let bar = ProgressBar::new(stages.len() as u64);
        bar.set_style(
            ProgressStyle::with_template(
                "{spinner} [{elapsed_precise}] {bar:30} {pos}/{len} {msg}",
            )
            .context("progress bar template")?,
        );
        bar.enable_steady_tick(Duration::from_millis(120));
        bar
    } else {
        ProgressBar::hidden()
    };

    let mut reports = Vec::new();
    let mut current = raw.clone();
    let mut next = PointCloud::new();
    for (i, (name, stage)) in stages.into_iter().enumerate() {
        bar.set_message(format!("{name} on {} points", current.len()));
        let report = FilterChain::new(stage).apply(&current, &mut next);
        for s in report.steps() {
            // Only the first stage's NaN pass can remove anything; later ones are bookkeeping.
            if i == 0 || s.step != Step::Nan {
                reports.push(*s);
            }
        }
        std::mem::swap(&mut current, &mut next);
        bar.inc(1);
    }
    bar.finish_and_clear();
    Ok((reports, current))
}

fn describe(step: Step, p: &FilterChainParams) -> String {
    match step {
        Step::Nan => "non-finite points".into(),
        Step::Edge => "flying pixels".into(),
        Step::Voxel => format!("leaf {} m", p.voxel_leaf_m.unwrap_or(f32::NAN)),
        Step::Sor => p.sor.map_or(String::new(), |s| {
            format!("k {}, mul {}", s.mean_k, s.std_mul)
        }),
        Step::Ror => p.ror.map_or(String::new(), |r| {
            format!("radius {} m, min {}", r.radius_m, r.min_neighbors)
        }),
    }
}

fn print_table(input: &Path, output: &Path, p: &FilterChainParams, steps: &[StepReport]) {
    println!("map prepare: {} -> {}", input.display(), output.display());
    println!(
        "  {:<6} {:<22} {:>10} {:>10} {:>10} {:>8}",
        "step", "parameters", "in", "out", "removed", "removed%"
    );
    let row = |name: &str, what: &str, i: usize, o: usize| {
        let pct = if i == 0 {
            0.0
        } else {
            100.0 * (i - o) as f64 / i as f64
        };
        println!(
            "  {name:<6} {what:<22} {i:>10} {o:>10} {:>10} {pct:>7.1}%",
            i - o
        );
    };
    for s in steps {
        row(s.name(), &describe(s.step, p), s.points_in, s.points_out);
    }
    if let (Some(first), Some(last)) = (steps.first(), steps.last()) {
        row("total", "", first.points_in, last.points_out);
    }
}

/// The warning for a step that removed most of its input, with the fix.
fn warning(s: &StepReport, p: &FilterChainParams) -> Option<String> {
    let f = s.removed_fraction();
    let pct = 100.0 * f;
    let head = format!(
        "{} removed {pct:.1} % of the points ({} of {})",
        s.name(),
        s.removed(),
        s.points_in
    );
    match s.step {
        Step::Nan | Step::Edge => (f > OUTLIER_WARN_FRACTION).then(|| {
            format!("{head}: the map is mostly invalid points; check that it is the right file")
        }),
        Step::Voxel => (f > VOXEL_WARN_FRACTION).then(|| {
            format!(
                "{head}: the leaf ({} m) is much coarser than the map's point spacing; use a smaller --voxel (e.g. 0.02) or --voxel off",
                p.voxel_leaf_m.unwrap_or(f32::NAN)
            )
        }),
        Step::Sor => (f > OUTLIER_WARN_FRACTION).then(|| {
            format!(
                "{head}: SOR should only drop isolated outliers; raise MUL (e.g. --sor 50,3) or use --sor off"
            )
        }),
        Step::Ror => (f > OUTLIER_WARN_FRACTION).then(|| {
            let spacing = p
                .voxel_leaf_m
                .map_or(String::new(), |l| format!(" (after a {l} m voxel grid points are ~{l} m apart)"));
            format!(
                "{head}: the radius is smaller than the point spacing{spacing}; use a radius of at least twice the spacing (e.g. --ror {},4) or --ror off",
                p.voxel_leaf_m.map_or(0.1, |l| (2.0 * l * 1000.0).round() / 1000.0)
            )
        }),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn step_overrides_parse_and_reject_nonsense() {
        assert_eq!(parse_voxel("0.03"), Ok(Override::Set(0.03)));
        assert_eq!(parse_voxel("off"), Ok(Override::Off));
        assert!(parse_voxel("-1").unwrap_err().contains("\"-1\""));
        assert_eq!(
            parse_sor("50, 3"),
            Ok(Override::Set(SorParams {
                mean_k: 50,
                std_mul: 3.0
            }))
        );
        assert!(parse_sor("50").unwrap_err().contains("K,MUL"));
        assert!(parse_sor("0,3").is_err());
        assert_eq!(
            parse_ror("0.06,4"),
            Ok(Override::Set(RorParams {
                radius_m: 0.06,
                min_neighbors: 4
            }))
        );
        assert!(parse_ror("0,4").unwrap_err().contains("R > 0"));
    }

    #[test]
    fn warnings_only_for_steps_that_remove_most_of_the_cloud() {
        let p = FilterChainParams::thesis();
        let rep = |step, i, o| StepReport {
            step,
            points_in: i,
            points_out: o,
        };
        let w = warning(&rep(Step::Ror, 9568, 9), &p).unwrap();
        assert!(
            w.contains("ror removed 99.9 %") && w.contains("--ror 0.2,4"),
            "{w}"
        );
        assert!(warning(&rep(Step::Ror, 100, 60), &p).is_none());
        assert!(warning(&rep(Step::Sor, 100, 40), &p)
            .unwrap()
            .contains("--sor"));
        // Thinning a dense map 10:1 is what a voxel grid is for.
        assert!(warning(&rep(Step::Voxel, 1000, 100), &p).is_none());
        assert!(warning(&rep(Step::Voxel, 1000, 10), &p)
            .unwrap()
            .contains("--voxel"));
    }
}
