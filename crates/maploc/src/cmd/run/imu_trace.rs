//! `--imu-source trace:FILE`: the IMU from a recorded PhidgetSpatial HID trace, decoded by the
//! real driver in the IMU thread and paced on the host clock (maploc_rt::paced_trace), with
//! depth from the `--source` recording or the simulator.

use std::path::{Path, PathBuf};
use std::time::Duration;

use anyhow::{bail, Context};

use maploc_devices::phidget::{PhidgetImu, Trace};
use maploc_devices::reconnect::{Backoff, Reconnecting, ThreadSleeper};
use maploc_geom::MonoTime;
use maploc_rt::paced_trace::{plan_trace, PacedTrace, TracePlan};
use maploc_rt::Pacer;

use super::RunArgs;
use crate::config::Config;

/// The trace `--imu-source` names, read and parsed (before anything slow starts), or `None`
/// for the `--source`'s own IMU. Errors name the file and the line at fault.
pub(super) fn requested(args: &RunArgs) -> anyhow::Result<Option<(PathBuf, Trace)>> {
    let Some(spec) = args.imu_source.as_deref() else {
        return Ok(None);
    };
    let Some(file) = spec.strip_prefix("trace:").filter(|f| !f.is_empty()) else {
        bail!("--imu-source {spec}: expected trace:FILE (a PhidgetSpatial HID trace)");
    };
    if args.source == "devices" {
        bail!(
            "--imu-source {spec}: replaces the IMU of a recording or the simulator; use it \
             with --source sequence:DIR[:N] or --source sim"
        );
    }
    if args.from != 0.0 {
        bail!("--imu-source {spec}: --from cannot trim a trace; cut the recording instead");
    }
    let trace = Trace::load(Path::new(file)).with_context(|| format!("--imu-source {spec}"))?;
    Ok(Some((PathBuf::from(file), trace)))
}

/// Decodes the trace ahead, aligned with the recording's first IMU sample; the error names
/// the file (and the line at fault).
pub(super) fn plan(
    path: &Path,
    trace: Trace,
    cfg: &Config,
    first_imu: MonoTime,
) -> anyhow::Result<(Trace, TracePlan)> {
    let plan = plan_trace(&trace, &cfg.devices.phidget, first_imu)
        .map_err(anyhow::Error::msg)
        .with_context(|| format!("--imu-source trace:{}", path.display()))?;
    println!(
        "run: IMU from the trace {}: {}, {} samples at {:.1} Hz, {} lost, shifted by {:.6} s \
         onto the recording's clock",
        path.display(),
        plan.device,
        plan.samples,
        plan.rate_hz,
        plan.stats.lost_samples,
        plan.shift_ns as f64 * 1e-9
    );
    Ok((trace, plan))
}

/// The driver on the paced trace, opened (its handshake replays now, in time) and
/// re-opened at the trace's re-plugs as a board would be.
pub(super) fn source(
    trace: Trace,
    plan: &TracePlan,
    pacer: Pacer,
) -> anyhow::Result<Reconnecting<PhidgetImu<PacedTrace>>> {
    let name = trace.name.clone();
    let transport = PacedTrace::new(trace, plan.shift_ns, pacer);
    let imu = PhidgetImu::open(transport, plan.config.clone())
        .with_context(|| format!("replaying the IMU trace {name}"))?;
    let backoff = Backoff {
        initial: Duration::from_millis(100),
        max: Duration::from_millis(500),
        factor: 2.0,
    };
    Ok(Reconnecting::new(imu, backoff, ThreadSleeper, 25))
}
