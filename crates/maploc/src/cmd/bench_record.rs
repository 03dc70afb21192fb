//! `maploc bench`'s recording stage: one 640x480 depth frame written as the recorder writes it
//! (encode, write, and a sync of the files and `clouds/` every 15 frames, as the writer's
//! 0.5 s batches at 30 Hz), in both depth formats, on the disk of `--record-dir`.

use std::path::Path;
use std::sync::Arc;
use std::time::Instant;

use anyhow::Context;

use maploc_cloud::DepthRange;
use maploc_formats::sequence::{CloudFormat, SequenceRecorder};
use maploc_formats::storage::RealStorage;
use maploc_geom::{DepthFrame, MonoTime};

/// What one format costs per frame.
pub struct FormatCost {
    pub format: CloudFormat,
    pub bytes_per_frame: f64,
    /// Writer-thread CPU per frame (encoding and the system calls), ms.
    pub cpu_ms: f64,
    /// Wall time per frame including the syncs, ms: below 33.3 it keeps up with 30 Hz.
    pub wall_ms: f64,
}

impl FormatCost {
    pub fn mb_per_s_at_30hz(&self) -> f64 {
        self.bytes_per_frame * 30.0 / 1e6
    }
}

/// CPU time of the calling thread, s.
fn thread_cpu_s() -> f64 {
    let mut ts = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: clock_gettime writes one timespec through a valid pointer.
    let r = unsafe { libc::clock_gettime(libc::CLOCK_THREAD_CPUTIME_ID, &mut ts) };
    if r != 0 {
        return 0.0;
    }
    ts.tv_sec as f64 + ts.tv_nsec as f64 * 1e-9
}

/// Records `frames` copies of `depth` (stamped 33 ms apart) in `format` under `dir`.
pub fn measure(
    dir: &Path,
    depth: &DepthFrame,
    range: DepthRange,
    format: CloudFormat,
    frames: usize,
) -> anyhow::Result<FormatCost> {
    let map_dir = dir.join(format!("bench-{}", format.extension()));
    let _ = std::fs::remove_dir_all(&map_dir);
    let mut rec = SequenceRecorder::create(Arc::new(RealStorage), &map_dir, 1, format, range)
        .with_context(|| format!("creating {}", map_dir.display()))?;
    rec.start(MonoTime::ZERO);
    let mut frame = depth.clone();
    let (cpu0, wall0) = (thread_cpu_s(), Instant::now());
    for i in 0..frames {
        frame.t = MonoTime(i as i64 * 33_333_333);
        rec.append_frame(&mut frame)?;
        if i % 15 == 14 {
            rec.sync()?;
        }
    }
    rec.finish()?;
    let n = frames.max(1) as f64;
    let cost = FormatCost {
        format,
        bytes_per_frame: rec.bytes_written() as f64 / n,
        cpu_ms: (thread_cpu_s() - cpu0) * 1e3 / n,
        wall_ms: wall0.elapsed().as_secs_f64() * 1e3 / n,
    };
    std::fs::remove_dir_all(&map_dir).with_context(|| format!("removing {}", map_dir.display()))?;
    Ok(cost)
}
