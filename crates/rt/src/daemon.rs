//! The live localizer: four threads, one job each, lock-free hand-offs between them.
//!
//! - **IMU** (pinned, SCHED_FIFO when permitted): reads the IMU source, runs our Madgwick
//!   filter on every sample, propagates the [`ImuSide`], applies the corrections that came
//!   back (at their frame's capture time: the delayed-fix path), answers the cloud thread's
//!   prediction requests, and hands every k-th estimate to the link thread without waiting.
//! - **depth**: reads the depth source into [`FramePool`] buffers and offers each frame in a
//!   latest-wins [`LatestSlot`]; a frame still waiting when a newer one arrives is dropped and
//!   counted. It never blocks on the cloud thread and never allocates.
//! - **cloud** (pinned): takes the newest frame, projects it, asks the IMU thread for the
//!   estimate at its capture time, runs the [`CloudSide`] (filter, ICP, gates) and sends the
//!   correction back.
//! - **link**: ODOMETRY from each estimate it is handed, HEARTBEAT at 1 Hz, and the answers
//!   it owes (TIMESYNC, COMMAND_ACK); it never blocks the IMU thread.
//!
//! Every blocking call has a timeout, so a stop request (or a source that went quiet) is seen
//! within about 100 ms. Channels are bounded crossbeam channels (preallocated arrays): no
//! allocation per message.

use std::sync::atomic::{AtomicBool, Ordering};

use crossbeam_channel::{bounded, Sender};

use maploc_cloud::projection::DepthRange;
use maploc_devices::{DepthSource, ImuSource};
use maploc_fusion::cloud_side::CloudSide;
use maploc_fusion::{Correction, FrameFilter, ImuSide, PoseEstimate, Registrar};
use maploc_geom::{DepthFrame, MonoTime};
use maploc_imu::Madgwick;
use maploc_link::{LinkParams, OutputFrames, UdpLink};

use crate::affinity::{self, RunParams};
use crate::counters::Counters;
use crate::loops::{
    cloud_loop, depth_loop, imu_loop, link_loop, CloudIo, ImuLoop, ToLink, FRAME_BUFFERS,
};
use crate::record::{FrameTap, ImuTap};
use crate::resume::PersistedState;
use crate::slot::LatestSlot;

/// What the daemon needs besides the sources and the localizer halves.
#[derive(Clone, Debug)]
pub struct DaemonParams {
    pub run: RunParams,
    pub link: LinkParams,
    /// `[camera] depth_range`: depth outside it is no point.
    pub depth_range: DepthRange,
    /// The IMU's sample rate, Hz (for the ODOMETRY decimation).
    pub imu_rate_hz: f64,
    /// Variance of one gyro sample, (rad/s)^2: the rates' covariance in ODOMETRY.
    pub gyro_variance: f64,
    /// Frame size the buffers are allocated for (a different one resizes them once).
    pub frame_size: (u32, u32),
}

/// Where the threads ended up, for the summary and the tests.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Placement {
    pub imu_cpus_allowed: Option<String>,
    pub cloud_cpus_allowed: Option<String>,
    pub link_cpus_allowed: Option<String>,
    pub imu_realtime: bool,
    pub warnings: Vec<String>,
}

/// Why the daemon stopped.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum Ended {
    /// A stop was requested (SIGINT / SIGTERM).
    Stopped,
    /// The IMU source has no more data (a recording's end).
    SourceEnded,
}

/// The localizer halves and the engines around them.
pub struct Parts<I, D, F: FrameFilter, R: Registrar> {
    pub imu_source: I,
    pub depth_source: D,
    pub imu_side: ImuSide,
    pub cloud_side: CloudSide<F, R>,
    pub madgwick: Madgwick,
    pub link: UdpLink,
    pub frames: OutputFrames,
    /// Where the IMU thread hands its state about once a second, for a restart to resume from
    /// (never waited on: a full channel skips that second).
    pub persist: Option<Sender<PersistedState>>,
    /// Recording while localizing (`run --record`): the IMU thread offers each sample with
    /// its orientation, the depth thread each frame; neither ever waits for the writer.
    pub record: Option<(ImuTap, FrameTap)>,
}

/// Runs until `stop` is set or the IMU source ends. A panic in any thread sets `stop` (see
/// [`stop_on_panic`]) and is re-raised here once the others have finished.
pub fn run<I, D, F, R>(
    parts: Parts<I, D, F, R>,
    params: &DaemonParams,
    stop: &AtomicBool,
    counters: &Counters,
) -> (Ended, Placement)
where
    I: ImuSource,
    D: DepthSource,
    F: FrameFilter + Send,
    R: Registrar + Send,
{
    let Parts {
        imu_source,
        depth_source,
        imu_side,
        cloud_side,
        madgwick,
        link,
        frames,
        persist,
        record,
    } = parts;
    let (record_imu, record_frames) = record.unzip();
    let (imu_core, cloud_core) = affinity::placement(&params.run, &affinity::allowed_cpus());
    let mut placement = Placement::default();
    if imu_core.is_none() {
        placement
            .warnings
            .push("one core: the IMU and cloud threads run unpinned".to_owned());
    }

    let slot = LatestSlot::<DepthFrame>::default();
    let (returned_tx, returned_rx) = bounded::<DepthFrame>(FRAME_BUFFERS);
    let (corr_tx, corr_rx) = bounded::<Correction>(4);
    let (req_tx, req_rx) = bounded::<(u64, MonoTime)>(1);
    let (resp_tx, resp_rx) = bounded::<(u64, PoseEstimate)>(1);
    let (link_tx, link_rx) = bounded::<ToLink>(64);
    let decimation = params.link.decimation(params.imu_rate_hz);

    let ended = std::thread::scope(|s| {
        let imu = std::thread::Builder::new()
            .name("maploc-imu".into())
            .spawn_scoped(s, {
                let p = params.run;
                move || {
                    counters.register_thread(0);
                    let place = pin(imu_core, Some(p.imu_fifo_priority));
                    let ended = imu_loop(
                        ImuLoop {
                            source: imu_source,
                            side: imu_side,
                            madgwick,
                            corrections: corr_rx,
                            requests: req_rx,
                            replies: resp_tx,
                            to_link: link_tx,
                            decimation,
                            persist,
                            persist_every: params.imu_rate_hz.round().max(1.0) as u64,
                            record: record_imu,
                        },
                        stop,
                        counters,
                    );
                    (ended, place)
                }
            })
            .expect("spawn the IMU thread");
        std::thread::Builder::new()
            .name("maploc-depth".into())
            .spawn_scoped(s, {
                let slot = slot.clone();
                let size = params.frame_size;
                move || {
                    counters.register_thread(1);
                    depth_loop(
                        depth_source,
                        &slot,
                        &returned_rx,
                        record_frames,
                        size,
                        stop,
                        counters,
                    )
                }
            })
            .expect("spawn the depth thread");
        let cloud = std::thread::Builder::new()
            .name("maploc-cloud".into())
            .spawn_scoped(s, {
                let slot = slot.clone();
                let range = params.depth_range;
                let pixels = params.frame_size.0 as usize * params.frame_size.1 as usize;
                move || {
                    counters.register_thread(2);
                    let place = pin(cloud_core, None);
                    cloud_loop(
                        cloud_side,
                        CloudIo {
                            slot: &slot,
                            returned: returned_tx,
                            requests: req_tx,
                            replies: resp_rx,
                            corrections: corr_tx,
                        },
                        &range,
                        pixels,
                        stop,
                        counters,
                    );
                    place
                }
            })
            .expect("spawn the cloud thread");
        let link_thread = std::thread::Builder::new()
            .name("maploc-link".into())
            .spawn_scoped(s, {
                let lp = params.link.clone();
                let gyro_variance = params.gyro_variance;
                // On the IMU's core, one FIFO step below it: that core idles between samples
                // (a step takes microseconds), so the link wakes at once and the IMU thread
                // still preempts it. On the busy cloud core it waited for the scheduler (p99
                // IMU -> ODOMETRY 3.9 ms instead of under 1 ms).
                let fifo = params.run.imu_fifo_priority.saturating_sub(1).max(1);
                let fifo = (params.run.imu_fifo_priority > 0).then_some(fifo);
                move || {
                    counters.register_thread(3);
                    let place = pin(imu_core, fifo);
                    link_loop(link, &lp, &frames, gyro_variance, &link_rx, counters);
                    place
                }
            })
            .expect("spawn the link thread");

        let (ended, imu_place) = imu.join().unwrap_or_else(|p| std::panic::resume_unwind(p));
        stop.store(true, Ordering::SeqCst);
        let cloud_place = cloud
            .join()
            .unwrap_or_else(|p| std::panic::resume_unwind(p));
        placement.imu_cpus_allowed = imu_place.cpus_allowed;
        placement.imu_realtime = imu_place.realtime;
        placement.warnings.extend(imu_place.warnings);
        placement.cloud_cpus_allowed = cloud_place.cpus_allowed;
        placement.warnings.extend(cloud_place.warnings);
        // The link ends once the IMU thread has dropped its end of the estimates channel.
        let link_place = link_thread
            .join()
            .unwrap_or_else(|p| std::panic::resume_unwind(p));
        placement.link_cpus_allowed = link_place.cpus_allowed;
        placement.warnings.extend(link_place.warnings);
        ended
    });
    (ended, placement)
}

/// Sets `stop` on any panic, so that the other threads end instead of waiting for one that
/// is gone; the panic then ends the process with a non-zero status.
pub fn stop_on_panic(stop: &'static AtomicBool) {
    let default = std::panic::take_hook();
    std::panic::set_hook(Box::new(move |info| {
        stop.store(true, Ordering::SeqCst);
        default(info);
    }));
}

struct ThreadPlace {
    cpus_allowed: Option<String>,
    realtime: bool,
    warnings: Vec<String>,
}

fn pin(core: Option<usize>, fifo: Option<u8>) -> ThreadPlace {
    let mut warnings = Vec::new();
    if let Some(c) = core {
        if let Err(e) = affinity::pin_current_thread(c) {
            warnings.push(e);
        }
    }
    let realtime = match fifo {
        Some(p) if p > 0 => match affinity::realtime_current_thread(p) {
            Ok(()) => true,
            Err(e) => {
                warnings.push(e);
                false
            }
        },
        _ => false,
    };
    ThreadPlace {
        cpus_allowed: affinity::current_thread_cpus_allowed(),
        realtime,
        warnings,
    }
}
