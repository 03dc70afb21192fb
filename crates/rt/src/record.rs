//! Recording while the sensors run: the IMU and depth threads hand their data to a writer
//! thread through bounded channels and never wait for it.
//!
//! - [`ImuTap`] (IMU thread): each sample with its Madgwick orientation, `try_send` into a
//!   channel of [`IMU_QUEUE`] records (8 s at 250 Hz); a full queue drops the sample, counted.
//! - [`FrameTap`] (depth thread): copies each frame into one of [`FRAME_BUFFERS`] buffers
//!   allocated at start and sends it; with none free the frame is dropped, counted. Frames run
//!   out of room long before IMU samples do, and the writer empties the IMU queue before each
//!   frame, so a writer that falls behind drops frames, never IMU samples before frames.
//! - the writer thread ([`start`]): the first `rest_s` seconds of IMU go to the rest recording
//!   (`imu_calibration.txt`, checked for motion); the sequence zero is the end of that segment;
//!   then every entry goes to a [`SequenceRecorder`], synced every [`SYNC_EVERY`] (or
//!   [`SYNC_SPAN_NS`] of data) and counted in `parameters.txt` every [`PARAMETERS_EVERY`] (or
//!   when the synced data is [`COUNT_LAG_NS`] past the count): a kill loses under a second of
//!   data even when the writer was starved of CPU. A write error (a full disk) stops the
//!   recording with one log line; the taps then see the writer gone and stop offering, so the
//!   sensor threads — and localization, and MAVLink — go on untouched.

use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::Arc;
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use crossbeam_channel::{bounded, Receiver, Select, Sender, TryRecvError, TrySendError};

use maploc_cloud::projection::DepthRange;
use maploc_formats::sequence::{CloudFormat, SequenceError, SequenceRecorder};
use maploc_formats::storage::Storage;
use maploc_geom::{DepthFrame, ImuRecord, Intrinsics, MonoTime, Pose};
use maploc_imu::calibration::{rest_calibration, rest_moved};

/// IMU records the writer may lag by before samples are dropped.
pub const IMU_QUEUE: usize = 2048;
/// Frame buffers between the depth thread and the writer (0.27 s at 30 Hz).
pub const FRAME_BUFFERS: usize = 8;
/// Longest time appended entries stay in memory before they are written and synced.
pub const SYNC_EVERY: Duration = Duration::from_millis(500);
/// How often `parameters.txt` is rewritten (after every other sync).
pub const PARAMETERS_EVERY: Duration = Duration::from_secs(1);
/// Most data (newest stamp minus oldest) one sync writes, ns.
pub const SYNC_SPAN_NS: i64 = 400_000_000;
/// `parameters.txt` is also rewritten when the synced data is this far past its count, ns:
/// with [`SYNC_SPAN_NS`] the files are never a second ahead of it.
pub const COUNT_LAG_NS: i64 = 450_000_000;

/// What to record and where.
#[derive(Clone, Debug)]
pub struct RecordParams {
    /// The map folder: the sequence goes to `<map_dir>/sequence_<n>/`.
    pub map_dir: PathBuf,
    pub sequence: u32,
    pub format: CloudFormat,
    /// Depth outside it is no point (PCD frames; written to `depth_camera.txt` for PNG).
    pub range: DepthRange,
    /// Seconds of IMU at the start that form the rest recording (0: none).
    pub rest_s: f64,
    /// `origin.txt`, when known.
    pub origin: Option<Pose>,
    /// The frame size the buffers are allocated for (another size resizes them once).
    pub frame_size: (u32, u32),
    /// A rest recording made before (host clock), written as `imu_calibration.txt` when
    /// `rest_s` is 0 (`run --record`: the one the localizer started from).
    pub given_rest: Vec<ImuRecord>,
    /// Also record the raw HID traffic handed to [`Recorder::trace`] (`phidget_trace.txt`).
    pub traces: bool,
}

/// Largest HID report kept whole (full-speed USB interrupt reports are at most 64 bytes).
pub const REPORT_MAX: usize = 64;

/// One HID event on its way to the writer (fixed size but for the rare attach).
#[derive(Clone, Debug)]
pub enum TraceItem {
    Attach(MonoTime, maploc_devices::phidget::HidDeviceInfo),
    Report {
        t: MonoTime,
        out: bool,
        len: usize,
        bytes: [u8; REPORT_MAX],
    },
    Detach(MonoTime),
}

/// The HID transport's end of the recorder (`--traces`): events are copied, never waited on.
pub struct TraceTap {
    tx: Sender<TraceItem>,
    counters: Arc<RecordCounters>,
}

impl TraceTap {
    pub fn offer(&mut self, t: MonoTime, e: maploc_devices::phidget::TraceEventRef<'_>) {
        use maploc_devices::phidget::TraceEventRef as E;
        let item = match e {
            E::Attach(info) => TraceItem::Attach(t, info.clone()),
            E::Detach => TraceItem::Detach(t),
            E::In(b) | E::Out(b) => {
                let len = b.len().min(REPORT_MAX);
                let mut bytes = [0; REPORT_MAX];
                bytes[..len].copy_from_slice(&b[..len]);
                TraceItem::Report {
                    t,
                    out: matches!(e, E::Out(_)),
                    len,
                    bytes,
                }
            }
        };
        if let Err(TrySendError::Full(_)) = self.tx.try_send(item) {
            self.counters
                .reports_dropped
                .fetch_add(1, Ordering::Relaxed);
        }
    }
}

/// What the taps and the writer count, read by the status line and the summary.
#[derive(Debug, Default)]
pub struct RecordCounters {
    /// Entries synced to the disk (what `parameters.txt` counts, or will at the next rewrite).
    pub imu_synced: AtomicU64,
    pub frames_synced: AtomicU64,
    /// Dropped because the writer was behind.
    pub imu_dropped: AtomicU64,
    pub frames_dropped: AtomicU64,
    /// Frames captured before the recording's zero (during the rest segment), not recorded.
    pub frames_before_start: AtomicU64,
    /// HID reports not traced because the writer was behind (`--traces`).
    pub reports_dropped: AtomicU64,
    pub bytes_written: AtomicU64,
    /// Set when a write failed and the recording stopped.
    pub stopped: AtomicBool,
}

/// How the recording ended.
#[derive(Clone, Debug, PartialEq)]
pub struct RecordSummary {
    pub dir: PathBuf,
    pub frames: u64,
    pub imu: u64,
    pub calibration: usize,
    pub frames_dropped: u64,
    pub imu_dropped: u64,
    pub frames_before_start: u64,
    pub bytes_written: u64,
    /// The error that stopped the recording early.
    pub stopped: Option<String>,
    /// Warnings (the rig moved during the rest segment, a missing rest segment).
    pub warnings: Vec<String>,
}

impl RecordSummary {
    /// One line for the command's summary.
    pub fn line(&self) -> String {
        let mut s = format!(
            "recorded {} frames and {} IMU samples (rest recording {}) to {}: {:.1} MB; dropped \
             {} frames and {} IMU samples (writer behind); {} frames before the start",
            self.frames,
            self.imu,
            self.calibration,
            self.dir.display(),
            self.bytes_written as f64 / 1e6,
            self.frames_dropped,
            self.imu_dropped,
            self.frames_before_start
        );
        if let Some(e) = &self.stopped {
            s.push_str(&format!("; STOPPED EARLY: {e}"));
        }
        s
    }
}

/// The IMU thread's end of the recorder.
pub struct ImuTap {
    tx: Sender<ImuRecord>,
    counters: Arc<RecordCounters>,
    off: bool,
}

impl ImuTap {
    /// Offers one sample; never waits.
    pub fn offer(&mut self, r: &ImuRecord) {
        if self.off {
            return;
        }
        match self.tx.try_send(*r) {
            Ok(()) => {}
            Err(TrySendError::Full(_)) => {
                self.counters.imu_dropped.fetch_add(1, Ordering::Relaxed);
            }
            Err(TrySendError::Disconnected(_)) => self.off = true,
        }
    }
}

/// The depth thread's end of the recorder.
pub struct FrameTap {
    tx: Sender<DepthFrame>,
    free: Receiver<DepthFrame>,
    counters: Arc<RecordCounters>,
    off: bool,
}

impl FrameTap {
    /// Copies `f` into a free buffer and offers it; never waits, never allocates (once the
    /// buffers have the frame's size).
    pub fn offer(&mut self, f: &DepthFrame) {
        if self.off {
            return;
        }
        let mut b = match self.free.try_recv() {
            Ok(b) => b,
            Err(TryRecvError::Empty) => {
                self.counters.frames_dropped.fetch_add(1, Ordering::Relaxed);
                return;
            }
            Err(TryRecvError::Disconnected) => {
                self.off = true;
                return;
            }
        };
        b.t = f.t;
        b.width = f.width;
        b.height = f.height;
        b.scale_m = f.scale_m;
        b.intrinsics = f.intrinsics;
        b.data.clear();
        b.data.extend_from_slice(&f.data);
        match self.tx.try_send(b) {
            Ok(()) => {}
            Err(TrySendError::Full(_)) => {
                self.counters.frames_dropped.fetch_add(1, Ordering::Relaxed);
            }
            Err(TrySendError::Disconnected(_)) => self.off = true,
        }
    }
}

/// The running recorder: its taps go to the sensor threads; [`wait`] takes the writer's
/// summary once they are dropped.
pub struct Recorder {
    pub imu: ImuTap,
    pub frames: FrameTap,
    /// With `traces`: for the HID transport (a `TeeTransport` sink).
    pub trace: Option<TraceTap>,
    pub counters: Arc<RecordCounters>,
    pub writer: JoinHandle<RecordSummary>,
}

/// Waits for the writer: it finishes once both taps are dropped (or it stopped on an error).
/// A panic in the writer is passed on.
pub fn wait(writer: JoinHandle<RecordSummary>) -> RecordSummary {
    writer
        .join()
        .unwrap_or_else(|p| std::panic::resume_unwind(p))
}

/// Creates the sequence folder (refusing an existing sequence), writes `origin.txt` and starts
/// the writer thread. `log` gets the writer's log lines (drops, the stop, the rest check).
pub fn start(
    params: RecordParams,
    storage: Arc<dyn Storage>,
    log: impl Fn(&str) + Send + 'static,
) -> Result<Recorder, SequenceError> {
    let mut rec = SequenceRecorder::create(
        storage,
        &params.map_dir,
        params.sequence,
        params.format,
        params.range,
    )?;
    if let Some(o) = &params.origin {
        rec.write_origin(o)?;
    }
    if params.traces {
        rec.with_trace(
            "# maploc record: the raw PhidgetSpatial HID traffic (maploc_devices::phidget::trace)\n",
        )?;
    }
    let counters = Arc::new(RecordCounters::default());
    let (trace_tx, trace_rx) = bounded(IMU_QUEUE);
    let (imu_tx, imu_rx) = bounded(IMU_QUEUE);
    let (frame_tx, frame_rx) = bounded(FRAME_BUFFERS);
    let (free_tx, free_rx) = bounded(FRAME_BUFFERS);
    let (w, h) = params.frame_size;
    for _ in 0..FRAME_BUFFERS {
        let _ = free_tx.try_send(DepthFrame {
            t: MonoTime::ZERO,
            width: w,
            height: h,
            data: Vec::with_capacity(w as usize * h as usize),
            scale_m: 0.001,
            intrinsics: Intrinsics {
                fx: 1.0,
                fy: 1.0,
                cx: 0.0,
                cy: 0.0,
            },
        });
    }
    let writer = Writer {
        rec,
        params,
        counters: counters.clone(),
        imu: imu_rx,
        frames: frame_rx,
        traces: trace_rx,
        trace_line: String::with_capacity(256),
        free: free_tx,
        rest: Vec::new(),
        first_imu: None,
        warnings: Vec::new(),
        log: Box::new(log),
        span: None,
        synced_upto: None,
        counted_upto: None,
    };
    let trace = writer.params.traces.then(|| TraceTap {
        tx: trace_tx,
        counters: counters.clone(),
    });
    let handle = std::thread::Builder::new()
        .name("maploc-record".into())
        .spawn(move || writer.run())
        .map_err(|e| SequenceError::Unwritable {
            path: PathBuf::from("maploc-record thread"),
            what: e.to_string(),
        })?;
    Ok(Recorder {
        imu: ImuTap {
            tx: imu_tx,
            counters: counters.clone(),
            off: false,
        },
        frames: FrameTap {
            tx: frame_tx,
            free: free_rx,
            counters: counters.clone(),
            off: false,
        },
        trace,
        counters,
        writer: handle,
    })
}

struct Writer {
    rec: SequenceRecorder,
    params: RecordParams,
    counters: Arc<RecordCounters>,
    imu: Receiver<ImuRecord>,
    frames: Receiver<DepthFrame>,
    traces: Receiver<TraceItem>,
    trace_line: String,
    free: Sender<DepthFrame>,
    rest: Vec<ImuRecord>,
    first_imu: Option<MonoTime>,
    warnings: Vec<String>,
    log: Box<dyn Fn(&str) + Send>,
    /// Oldest and newest stamps appended since the last sync.
    span: Option<(MonoTime, MonoTime)>,
    /// Newest stamp synced, and newest counted in `parameters.txt`.
    synced_upto: Option<MonoTime>,
    counted_upto: Option<MonoTime>,
}

impl Writer {
    fn run(mut self) -> RecordSummary {
        let stopped = self.write_all().err().map(|e| e.to_string());
        if let Some(e) = &stopped {
            self.counters.stopped.store(true, Ordering::SeqCst);
            let c = self.rec.synced();
            (self.log)(&format!(
                "recording stopped (host t = {:.3} s): {e}; localization goes on; the {} frames \
                 and {} IMU samples synced to {} stay readable",
                maploc_devices::clock::host_now().0 as f64 * 1e-9,
                c.frames,
                c.imu,
                self.rec.dir().display()
            ));
            // What was synced is counted, if the disk still takes a small file.
            let _ = self.rec.write_parameters();
        }
        let c = self.rec.synced();
        let load = |a: &AtomicU64| a.load(Ordering::Relaxed);
        RecordSummary {
            dir: self.rec.dir().to_owned(),
            frames: c.frames as u64,
            imu: c.imu as u64,
            calibration: self.rest.len(),
            frames_dropped: load(&self.counters.frames_dropped),
            imu_dropped: load(&self.counters.imu_dropped),
            frames_before_start: load(&self.counters.frames_before_start),
            bytes_written: self.rec.bytes_written(),
            stopped,
            warnings: self.warnings,
        }
    }

    /// Writes until both taps are gone, then finishes; the first error ends it.
    fn write_all(&mut self) -> Result<(), SequenceError> {
        let (mut last_sync, mut last_params, mut last_log) =
            (Instant::now(), Instant::now(), Instant::now());
        let (mut imu_open, mut frames_open) = (true, true);
        let mut dropped_logged = (0, 0);
        while imu_open || frames_open {
            // Every IMU record (and HID report) first: a slow writer drops frames, not samples.
            while let Ok(item) = self.traces.try_recv() {
                self.on_trace(&item);
            }
            loop {
                match self.imu.try_recv() {
                    Ok(r) => self.on_imu(r)?,
                    Err(TryRecvError::Empty) => break,
                    Err(TryRecvError::Disconnected) => {
                        imu_open = false;
                        break;
                    }
                }
            }
            match self.frames.try_recv() {
                Ok(f) => self.on_frame(f)?,
                Err(TryRecvError::Disconnected) => frames_open = false,
                Err(TryRecvError::Empty) => {
                    let mut sel = Select::new();
                    if imu_open {
                        sel.recv(&self.imu);
                    }
                    if frames_open {
                        sel.recv(&self.frames);
                    }
                    let _ = sel.ready_timeout(Duration::from_millis(50));
                }
            }
            // By the clock, and by the data too: a writer starved of CPU catches up in batches
            // of at most SYNC_SPAN of data, so what the disk holds stays within a second of the
            // count whatever the machine does.
            let span = self.span.map_or(0, |(first, newest)| newest - first);
            if last_sync.elapsed() >= SYNC_EVERY || span >= SYNC_SPAN_NS {
                self.sync()?;
                last_sync = Instant::now();
                // Right after a sync, so the count covers everything on the disk.
                let uncounted = match (self.synced_upto, self.counted_upto) {
                    (Some(s), Some(c)) => s - c,
                    (Some(_), None) => i64::MAX,
                    _ => 0,
                };
                if last_params.elapsed() >= PARAMETERS_EVERY - SYNC_EVERY / 2
                    || uncounted >= COUNT_LAG_NS
                {
                    self.rec.write_parameters()?;
                    self.counted_upto = self.synced_upto;
                    last_params = Instant::now();
                }
            }
            if last_log.elapsed() >= Duration::from_secs(1) {
                let c = &self.counters;
                let now = (
                    c.frames_dropped.load(Ordering::Relaxed),
                    c.imu_dropped.load(Ordering::Relaxed),
                );
                if now != dropped_logged {
                    (self.log)(&format!(
                        "writer behind: {} frames and {} IMU samples dropped so far",
                        now.0, now.1
                    ));
                    dropped_logged = now;
                }
                last_log = Instant::now();
            }
        }
        while let Ok(item) = self.traces.try_recv() {
            self.on_trace(&item);
        }
        if self.rec.zero().is_none() {
            // Stopped during the rest segment: what there is of it still counts.
            self.end_rest()?;
        }
        self.rec.finish()?;
        self.publish();
        Ok(())
    }

    fn sync(&mut self) -> Result<(), SequenceError> {
        self.rec.sync()?;
        if let Some((_, newest)) = self.span.take() {
            self.synced_upto = Some(newest);
        }
        self.publish();
        Ok(())
    }

    fn publish(&self) {
        let c = self.rec.synced();
        self.counters
            .imu_synced
            .store(c.imu as u64, Ordering::Relaxed);
        self.counters
            .frames_synced
            .store(c.frames as u64, Ordering::Relaxed);
        self.counters
            .bytes_written
            .store(self.rec.bytes_written(), Ordering::Relaxed);
    }

    fn on_imu(&mut self, r: ImuRecord) -> Result<(), SequenceError> {
        if self.rec.zero().is_none() {
            let first = *self.first_imu.get_or_insert(r.sample.t);
            let end = first + (self.params.rest_s.max(0.0) * 1e9).round() as i64;
            if r.sample.t < end {
                self.rest.push(r);
                return Ok(());
            }
            self.rec.start(end);
            self.end_rest()?;
        }
        self.rec.append_imu(&r)?;
        self.appended(r.sample.t);
        Ok(())
    }

    /// Widens the span of data waiting for the next sync.
    fn appended(&mut self, t: MonoTime) {
        let (first, newest) = self.span.get_or_insert((t, t));
        *first = (*first).min(t);
        *newest = (*newest).max(t);
    }

    /// Writes the rest recording (and warns when the rig moved during it).
    fn end_rest(&mut self) -> Result<(), SequenceError> {
        if self.params.rest_s <= 0.0 {
            if self.params.given_rest.is_empty() {
                return Ok(());
            }
            self.rest = std::mem::take(&mut self.params.given_rest);
        }
        match rest_calibration(&self.rest) {
            Ok(cal) => {
                if let Some(why) = rest_moved(&cal) {
                    let w = format!(
                        "the rig moved during the {:.1} s rest segment ({why}): its gravity \
                         and gyro bias are off; record again with the rig still, or replay with \
                         gravity configured",
                        cal.duration_s
                    );
                    (self.log)(&format!("warning: {w}"));
                    self.warnings.push(w);
                }
            }
            Err(e) => self.warnings.push(format!("no rest recording: {e}")),
        }
        self.rec.write_calibration(&self.rest)
    }

    fn on_trace(&mut self, item: &TraceItem) {
        use maploc_devices::phidget::TraceEventRef as E;
        self.trace_line.clear();
        match item {
            TraceItem::Attach(t, info) => E::Attach(info).write_line(*t, &mut self.trace_line),
            TraceItem::Detach(t) => E::Detach.write_line(*t, &mut self.trace_line),
            TraceItem::Report { t, out, len, bytes } => {
                let b = &bytes[..*len];
                let e = if *out { E::Out(b) } else { E::In(b) };
                e.write_line(*t, &mut self.trace_line);
            }
        }
        self.rec.append_trace(&self.trace_line);
    }

    fn on_frame(&mut self, mut f: DepthFrame) -> Result<(), SequenceError> {
        let r = match self.rec.zero() {
            Some(zero) if f.t >= zero => {
                let t = f.t;
                self.rec.append_frame(&mut f).map(|()| self.appended(t))
            }
            _ => {
                self.counters
                    .frames_before_start
                    .fetch_add(1, Ordering::Relaxed);
                Ok(())
            }
        };
        let _ = self.free.try_send(f);
        r
    }
}

/// `maploc record`'s IMU thread: each sample through our Madgwick filter into the tap, until
/// `stop` or the source ends (which sets `stop`). A quiet source is waited on, never fatal.
pub fn imu_record_loop<I: maploc_devices::ImuSource>(
    mut source: I,
    mut madgwick: maploc_imu::Madgwick,
    mut tap: ImuTap,
    stop: &AtomicBool,
    samples: &AtomicU64,
) {
    while !stop.load(Ordering::Relaxed) {
        match source.next_sample(crate::loops::IMU_WAIT) {
            Ok(sample) => {
                let orientation = madgwick.update(&sample);
                tap.offer(&ImuRecord {
                    sample,
                    orientation,
                });
                samples.fetch_add(1, Ordering::Relaxed);
            }
            Err(maploc_devices::SourceError::Ended { .. }) => {
                stop.store(true, Ordering::SeqCst);
            }
            Err(_) => {}
        }
    }
}

/// `maploc record`'s depth thread: each frame into the tap, until `stop`; the frames ending
/// early (a recording's) is no reason to stop the IMU.
pub fn depth_record_loop<D: maploc_devices::DepthSource>(
    mut source: D,
    mut tap: FrameTap,
    (width, height): (u32, u32),
    stop: &AtomicBool,
    frames: &AtomicU64,
) {
    let mut buf = DepthFrame {
        t: MonoTime::ZERO,
        width,
        height,
        data: vec![0; width as usize * height as usize],
        scale_m: 0.001,
        intrinsics: Intrinsics {
            fx: 1.0,
            fy: 1.0,
            cx: 0.0,
            cy: 0.0,
        },
    };
    while !stop.load(Ordering::Relaxed) {
        match source.next_frame(crate::loops::FRAME_WAIT, &mut buf) {
            Ok(()) => {
                tap.offer(&buf);
                frames.fetch_add(1, Ordering::Relaxed);
            }
            Err(maploc_devices::SourceError::Ended { .. }) => {
                while !stop.load(Ordering::Relaxed) {
                    std::thread::sleep(crate::loops::FRAME_WAIT);
                }
            }
            Err(_) => {}
        }
    }
}
