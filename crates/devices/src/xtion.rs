//! The ASUS Xtion (PS1080, USB 1d27:0600/0601) depth stream through OpenNI2's C API
//! (feature `openni2`). Also opens OpenNI2's built-in `Dummy` device, which CI uses.
//!
//! Safety rules this module keeps (build-and-devices.md sections 3-5):
//! - one process-wide, locked init/shutdown reference count ([`OniRuntime`]): an unmatched
//!   `oniShutdown` corrupts the library's own unlocked counter;
//! - handles exist only inside owning wrappers, so a NULL or closed handle never reaches C;
//! - `oniStreamReadFrame` blocks forever without a queued frame: it is only called after
//!   `oniWaitForAnyStream` said one is ready;
//! - the extended error text is read right after the failing call, on the same thread;
//! - teardown is stop, wait 100 ms, destroy (the Dummy driver's frame thread outlives a
//!   stopped stream and crashes a quick destroy/shutdown), then close, unregister, shutdown;
//! - callbacks only set atomics (a panic in an `extern "C"` fn would abort).

use std::ffi::{c_void, CStr, CString};
use std::ptr;
use std::sync::atomic::{AtomicBool, AtomicU32, Ordering};
use std::sync::{Mutex, OnceLock};
use std::time::Duration;

use maploc_geom::{DepthFrame, Intrinsics};
use openni2_sys as oni;

use crate::clock::{host_now, TimeMapper};
use crate::error::SourceError;
use crate::source::{copy_depth_rows, DepthSource, Reopen};

pub use crate::xtion_config::{
    DepthUnits, VideoMode, XtionConfig, PS1080_FOV_RAD, XTION_PIDS, XTION_VID,
};

fn pixel_format(u: DepthUnits) -> oni::OniPixelFormat {
    match u {
        DepthUnits::Mm1 => oni::OniPixelFormat::ONI_PIXEL_FORMAT_DEPTH_1_MM,
        DepthUnits::Um100 => oni::OniPixelFormat::ONI_PIXEL_FORMAT_DEPTH_100_UM,
    }
}

fn units_of(f: oni::OniPixelFormat) -> Option<DepthUnits> {
    match f {
        oni::OniPixelFormat::ONI_PIXEL_FORMAT_DEPTH_1_MM => Some(DepthUnits::Mm1),
        oni::OniPixelFormat::ONI_PIXEL_FORMAT_DEPTH_100_UM => Some(DepthUnits::Um100),
        _ => None,
    }
}

/// A failed OpenNI2 call with the library's extended error text (trimmed).
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
#[error("{call} failed: {} ({status}){}", status_name(*.status), if .text.is_empty() { String::new() } else { format!(": {}", .text) })]
pub struct OniError {
    pub call: &'static str,
    pub status: u32,
    pub text: String,
}

pub fn status_name(s: u32) -> &'static str {
    match s {
        0 => "OK",
        1 => "ERROR",
        2 => "NOT_IMPLEMENTED",
        3 => "NOT_SUPPORTED",
        4 => "BAD_PARAMETER",
        5 => "OUT_OF_FLOW",
        6 => "NO_DEVICE",
        102 => "TIME_OUT",
        _ => "unknown status",
    }
}

/// The extended error text as one line: entries are "\t...\n", sometimes "\n\n" apart.
pub fn tidy_error_text(raw: &str) -> String {
    raw.split('\n')
        .map(str::trim)
        .filter(|l| !l.is_empty())
        .collect::<Vec<_>>()
        .join("; ")
}

fn extended_error() -> String {
    // SAFETY: returns a pointer to the library's NUL-terminated buffer (or NULL); copied at once.
    let p = unsafe { oni::oniGetExtendedError() };
    if p.is_null() {
        return String::new();
    }
    // SAFETY: non-NULL and NUL-terminated per the API.
    tidy_error_text(&unsafe { CStr::from_ptr(p) }.to_string_lossy())
}

fn check(call: &'static str, status: oni::OniStatus) -> Result<(), OniError> {
    if status == oni::OniStatus::ONI_STATUS_OK {
        Ok(())
    } else {
        Err(OniError {
            call,
            status: status.0,
            text: extended_error(),
        })
    }
}

/// One reference on the process-wide OpenNI2 initialization.
#[derive(Debug)]
pub struct OniRuntime(());

static RUNTIME_REFS: Mutex<usize> = Mutex::new(0);

impl OniRuntime {
    /// Initializes OpenNI2 on the first reference. Note `oniInitialize` changes the process's
    /// current directory for a moment: acquire before starting threads that use relative paths.
    pub fn acquire() -> Result<Self, OniError> {
        let mut n = RUNTIME_REFS.lock().unwrap_or_else(|p| p.into_inner());
        if *n == 0 {
            // SAFETY: plain call; paired with exactly one oniShutdown in Drop (same lock).
            check("oniInitialize", unsafe {
                oni::oniInitialize(oni::ONI_API_VERSION_VALUE)
            })?;
        }
        *n += 1;
        Ok(OniRuntime(()))
    }
}

impl Drop for OniRuntime {
    fn drop(&mut self) {
        let mut n = RUNTIME_REFS.lock().unwrap_or_else(|p| p.into_inner());
        *n = n.saturating_sub(1);
        if *n == 0 {
            // SAFETY: the count was > 0, so this matches the successful oniInitialize.
            unsafe { oni::oniShutdown() };
        }
    }
}

/// Picks `wanted` from the device's modes, or says which modes it has.
pub fn choose_mode(available: &[VideoMode], wanted: VideoMode) -> Result<VideoMode, String> {
    if available.contains(&wanted) {
        return Ok(wanted);
    }
    let list: Vec<String> = available.iter().map(VideoMode::to_string).collect();
    Err(format!(
        "no depth mode {wanted}; the device offers: {} (set camera.mode to one of them)",
        if list.is_empty() {
            "none".to_string()
        } else {
            list.join(", ")
        }
    ))
}

/// Intrinsics from the device's field of view, or (with a warning) the configured ones.
pub fn intrinsics_for(
    mode: VideoMode,
    fov: Result<(f32, f32), OniError>,
    configured: Option<Intrinsics>,
) -> (Intrinsics, Option<String>) {
    match fov {
        Ok((h, v))
            if h.is_finite() && v.is_finite() && h > 0.0 && v > 0.0 && h < 3.1 && v < 3.1 =>
        {
            (
                Intrinsics::from_fov(mode.width, mode.height, f64::from(h), f64::from(v)),
                None,
            )
        }
        other => {
            let why = match other {
                Ok((h, v)) => format!("it reported an implausible field of view ({h}, {v}) rad"),
                Err(e) => e.to_string(),
            };
            let (k, whose) = match configured {
                Some(k) => (k, "the configured"),
                None => (
                    Intrinsics::from_fov(
                        mode.width,
                        mode.height,
                        PS1080_FOV_RAD.0,
                        PS1080_FOV_RAD.1,
                    ),
                    "the common PS1080",
                ),
            };
            let w = format!(
                "device cannot report its field of view ({why}); using {whose} intrinsics fx={:.1} fy={:.1} cx={:.1} cy={:.1}",
                k.fx, k.fy, k.cx, k.cy
            );
            (k, Some(w))
        }
    }
}

/// What the device callbacks share with the reader (set only through atomics).
struct CallbackState {
    uri: OnceLock<Vec<u8>>,
    disconnected: AtomicBool,
    state: AtomicU32,
}

unsafe extern "C" fn on_connected(_info: *const oni::OniDeviceInfo, _cookie: *mut c_void) {}

unsafe extern "C" fn on_disconnected(info: *const oni::OniDeviceInfo, cookie: *mut c_void) {
    if info.is_null() || cookie.is_null() {
        return;
    }
    // SAFETY: the cookie is the Box<CallbackState> that outlives the registration.
    let st = unsafe { &*(cookie as *const CallbackState) };
    // SAFETY: the library passes a valid info for the duration of the call.
    let uri = unsafe { &(*info).uri };
    if let Some(ours) = st.uri.get() {
        let theirs = uri.iter().take_while(|c| **c != 0).map(|c| *c as u8);
        if theirs.eq(ours.iter().copied()) {
            st.disconnected.store(true, Ordering::SeqCst);
        }
    }
}

unsafe extern "C" fn on_state(
    _info: *const oni::OniDeviceInfo,
    state: oni::OniDeviceState,
    cookie: *mut c_void,
) {
    if cookie.is_null() {
        return;
    }
    // SAFETY: as in on_disconnected.
    let st = unsafe { &*(cookie as *const CallbackState) };
    st.state.store(state.0, Ordering::SeqCst);
}

struct Callbacks {
    handle: oni::OniCallbackHandle,
    state: Box<CallbackState>,
}

impl Callbacks {
    fn register() -> Result<Self, OniError> {
        let state = Box::new(CallbackState {
            uri: OnceLock::new(),
            disconnected: AtomicBool::new(false),
            state: AtomicU32::new(0),
        });
        // All three members given: the core registers each without a NULL check.
        let mut cbs = oni::OniDeviceCallbacks {
            deviceConnected: Some(on_connected),
            deviceDisconnected: Some(on_disconnected),
            deviceStateChanged: Some(on_state),
        };
        let mut handle: oni::OniCallbackHandle = ptr::null_mut();
        let cookie = &*state as *const CallbackState as *mut c_void;
        // SAFETY: valid pointers; the cookie lives in `state` until after unregistering.
        check("oniRegisterDeviceCallbacks", unsafe {
            oni::oniRegisterDeviceCallbacks(&mut cbs, cookie, &mut handle)
        })?;
        Ok(Callbacks { handle, state })
    }
}

impl Drop for Callbacks {
    fn drop(&mut self) {
        // SAFETY: the handle came from a successful registration; unregistered once.
        unsafe { oni::oniUnregisterDeviceCallbacks(self.handle) };
    }
}

struct Device(oni::OniDeviceHandle);

impl Drop for Device {
    fn drop(&mut self) {
        // SAFETY: non-NULL handle from a successful oniDeviceOpen; closed once.
        let s = unsafe { oni::oniDeviceClose(self.0) };
        if s != oni::OniStatus::ONI_STATUS_OK {
            tracing::warn!("oniDeviceClose: {}", status_name(s.0));
        }
    }
}

struct Stream {
    h: oni::OniStreamHandle,
    started: bool,
}

impl Drop for Stream {
    fn drop(&mut self) {
        if self.started {
            // SAFETY: valid started stream.
            unsafe { oni::oniStreamStop(self.h) };
            // The Dummy driver's frame thread is stopped but not joined: give it time to
            // finish its last frame before the stream (and later the .so) goes away.
            std::thread::sleep(Duration::from_millis(100));
        }
        // SAFETY: valid stream from oniDeviceCreateStream; destroyed once.
        unsafe { oni::oniStreamDestroy(self.h) };
    }
}

/// Releases a frame on every path.
struct FrameRef(*mut oni::OniFrame);

impl Drop for FrameRef {
    fn drop(&mut self) {
        // SAFETY: a frame from a successful oniStreamReadFrame, released once.
        unsafe { oni::oniFrameRelease(self.0) };
    }
}

/// An open device and stream. Field order is drop order: stream, device, callbacks.
struct Open {
    stream: Stream,
    _device: Device,
    callbacks: Callbacks,
}

// SAFETY: OpenNI2 handles may be used from any thread; `&mut self` on the source ensures
// one thread at a time. The callback state is only touched through atomics.
unsafe impl Send for Open {}

/// The depth stream as a [`DepthSource`].
pub struct XtionSource {
    open: Option<Open>,
    cfg: XtionConfig,
    name: String,
    uri: String,
    mode: VideoMode,
    modes: Vec<VideoMode>,
    intrinsics: Intrinsics,
    warnings: Vec<String>,
    mapper: TimeMapper,
    frames: u64,
    // Last: OpenNI2 shuts down only after everything above is closed.
    _runtime: OniRuntime,
}

fn wanted_label(cfg: &XtionConfig) -> String {
    match &cfg.uri {
        Some(u) => format!("depth camera '{u}'"),
        None => format!(
            "Xtion {XTION_VID:04x}:{:04x}/{:04x}",
            XTION_PIDS[0], XTION_PIDS[1]
        ),
    }
}

fn c_chars(a: &[std::os::raw::c_char]) -> String {
    let bytes: Vec<u8> = a
        .iter()
        .take_while(|c| **c != 0)
        .map(|c| *c as u8)
        .collect();
    String::from_utf8_lossy(&bytes).into_owned()
}

/// The first Xtion in OpenNI2's device list, or why there is none.
fn find_xtion() -> Result<String, SourceError> {
    let mut list: *mut oni::OniDeviceInfo = ptr::null_mut();
    let mut n = 0;
    let label = wanted_label(&XtionConfig::default());
    // SAFETY: out-pointers are valid; the list is released below.
    check("oniGetDeviceList", unsafe {
        oni::oniGetDeviceList(&mut list, &mut n)
    })
    .map_err(|e| SourceError::device(&label, e.to_string()))?;
    let mut found = None;
    if !list.is_null() {
        // SAFETY: the library returned `n` entries at `list`.
        let infos = unsafe { std::slice::from_raw_parts(list, n.max(0) as usize) };
        found = infos
            .iter()
            .find(|i| i.usbVendorId == XTION_VID && XTION_PIDS.contains(&i.usbProductId))
            .map(|i| c_chars(&i.uri));
        // SAFETY: releasing the list we were given.
        unsafe { oni::oniReleaseDeviceList(list) };
    }
    found.ok_or_else(|| SourceError::Disconnected {
        device: label,
        detail: "no Xtion (USB 1d27:0600 or 1d27:0601) found by OpenNI2: plug it in (USB 2 port), \
                 then run `maploc devices` to check it is visible and that this user may open it"
            .into(),
    })
}

impl XtionSource {
    /// Opens the device and starts the depth stream as configured.
    pub fn open(cfg: XtionConfig) -> Result<Self, SourceError> {
        let mut s = XtionSource::closed(cfg)?;
        s.connect()?;
        Ok(s)
    }

    /// Validates `cfg` and initializes OpenNI2 without opening the device: the first read
    /// reports `Disconnected`, so a [`crate::reconnect::Reconnecting`] wrapper opens it once
    /// the camera is plugged in.
    pub fn closed(cfg: XtionConfig) -> Result<Self, SourceError> {
        let label = wanted_label(&cfg);
        cfg.validate().map_err(|m| SourceError::device(&label, m))?;
        let runtime =
            OniRuntime::acquire().map_err(|e| SourceError::device(&label, e.to_string()))?;
        Ok(XtionSource {
            open: None,
            name: label,
            uri: String::new(),
            mode: cfg.mode,
            modes: Vec::new(),
            intrinsics: Intrinsics::xtion_vga(),
            warnings: Vec::new(),
            mapper: TimeMapper::default(),
            frames: 0,
            cfg,
            _runtime: runtime,
        })
    }

    /// Warnings from the last open (no field of view, mirroring not switchable, ...).
    pub fn warnings(&self) -> &[String] {
        &self.warnings
    }

    pub fn intrinsics(&self) -> Intrinsics {
        self.intrinsics
    }

    pub fn mode(&self) -> VideoMode {
        self.mode
    }

    /// The device's depth modes, as its sensor info listed them.
    pub fn modes(&self) -> &[VideoMode] {
        &self.modes
    }

    pub fn uri(&self) -> &str {
        &self.uri
    }

    fn fail(&self, e: OniError) -> SourceError {
        SourceError::device(&self.name, e.to_string())
    }

    fn warn(&mut self, w: String) {
        tracing::warn!("{}: {w}", self.name);
        self.warnings.push(w);
    }

    fn connect(&mut self) -> Result<(), SourceError> {
        self.warnings.clear();
        let callbacks = Callbacks::register().map_err(|e| self.fail(e))?;
        let uri = match &self.cfg.uri {
            Some(u) => u.clone(),
            None => find_xtion()?,
        };
        let c_uri = CString::new(uri.clone())
            .map_err(|_| SourceError::device(&self.name, "device URI contains a NUL byte"))?;
        let mut dh: oni::OniDeviceHandle = ptr::null_mut();
        // SAFETY: valid C string and out-pointer.
        let status = unsafe { oni::oniDeviceOpen(c_uri.as_ptr(), &mut dh) };
        if let Err(e) = check("oniDeviceOpen", status) {
            return Err(if status == oni::OniStatus::ONI_STATUS_NO_DEVICE {
                SourceError::Disconnected {
                    device: self.name.clone(),
                    detail: format!("{e}; check the URI, or `maploc devices`"),
                }
            } else {
                self.fail(e)
            });
        }
        if dh.is_null() {
            return Err(SourceError::device(
                &self.name,
                "oniDeviceOpen returned no handle",
            ));
        }
        let device = Device(dh);

        let mut info = oni::OniDeviceInfo::default();
        // SAFETY: valid device and out-struct.
        check("oniDeviceGetInfo", unsafe {
            oni::oniDeviceGetInfo(dh, &mut info)
        })
        .map_err(|e| self.fail(e))?;
        self.uri = c_chars(&info.uri);
        let product = format!("{} {}", c_chars(&info.vendor), c_chars(&info.name));
        let product = match product.trim() {
            "" => "depth camera",
            p => p,
        };
        self.name = format!(
            "{product} {:04x}:{:04x} '{}'",
            info.usbVendorId, info.usbProductId, self.uri
        );
        let _ = callbacks.state.uri.set(self.uri.as_bytes().to_vec());

        self.registration_off(dh);

        // SAFETY: valid device; the returned info is owned by the library while open.
        let si = unsafe { oni::oniDeviceGetSensorInfo(dh, oni::OniSensorType::ONI_SENSOR_DEPTH) };
        if si.is_null() {
            return Err(SourceError::device(
                &self.name,
                "the device has no depth sensor",
            ));
        }
        // SAFETY: non-NULL sensor info with `numSupportedVideoModes` entries.
        let si = unsafe { &*si };
        self.modes = if si.pSupportedVideoModes.is_null() {
            Vec::new()
        } else {
            // SAFETY: as above.
            unsafe {
                std::slice::from_raw_parts(
                    si.pSupportedVideoModes,
                    si.numSupportedVideoModes.max(0) as usize,
                )
            }
            .iter()
            .filter_map(|m| {
                Some(VideoMode {
                    width: m.resolutionX.try_into().ok()?,
                    height: m.resolutionY.try_into().ok()?,
                    fps: m.fps.try_into().ok()?,
                    units: units_of(m.pixelFormat)?,
                })
            })
            .collect()
        };
        let mode = choose_mode(&self.modes, self.cfg.mode)
            .map_err(|m| SourceError::device(&self.name, m))?;

        let mut sh: oni::OniStreamHandle = ptr::null_mut();
        // SAFETY: valid device and out-pointer.
        check("oniDeviceCreateStream", unsafe {
            oni::oniDeviceCreateStream(dh, oni::OniSensorType::ONI_SENSOR_DEPTH, &mut sh)
        })
        .map_err(|e| self.fail(e))?;
        if sh.is_null() {
            return Err(SourceError::device(
                &self.name,
                "oniDeviceCreateStream returned no handle",
            ));
        }
        let mut stream = Stream {
            h: sh,
            started: false,
        };

        let vm = oni::OniVideoMode {
            pixelFormat: pixel_format(mode.units),
            resolutionX: mode.width as i32,
            resolutionY: mode.height as i32,
            fps: mode.fps as i32,
        };
        match set_stream_property(sh, oni::ONI_STREAM_PROPERTY_VIDEO_MODE as i32, &vm) {
            Ok(()) => {}
            // The Dummy driver refuses to set any mode, even its only one: fine if the
            // read-back below shows the stream already is in the wanted mode.
            Err(e) if not_implemented(&e) => self.warn(format!(
                "the driver cannot set the video mode ({e}); checking its current mode"
            )),
            Err(e) => return Err(self.fail(e)),
        }
        let back: oni::OniVideoMode =
            get_stream_property(sh, oni::ONI_STREAM_PROPERTY_VIDEO_MODE as i32)
                .map_err(|e| self.fail(e))?;
        if (
            back.resolutionX,
            back.resolutionY,
            back.fps,
            back.pixelFormat,
        ) != (vm.resolutionX, vm.resolutionY, vm.fps, vm.pixelFormat)
        {
            return Err(SourceError::device(
                &self.name,
                format!(
                    "asked for {mode} but the stream reports {}x{}@{} format {}",
                    back.resolutionX, back.resolutionY, back.fps, back.pixelFormat.0
                ),
            ));
        }
        self.mode = mode;

        // Mirroring off: the CAM frame is x right, y down as the sensor sees it.
        let off: oni::OniBool = 0;
        match set_stream_property(sh, oni::ONI_STREAM_PROPERTY_MIRRORING as i32, &off) {
            Ok(()) => {
                let m: oni::OniBool =
                    get_stream_property(sh, oni::ONI_STREAM_PROPERTY_MIRRORING as i32)
                        .map_err(|e| self.fail(e))?;
                if m != 0 {
                    return Err(SourceError::device(
                        &self.name,
                        "mirroring stays on after turning it off",
                    ));
                }
            }
            Err(e) if not_implemented(&e) => self.warn(format!(
                "mirroring cannot be set ({e}); assuming the driver does not mirror"
            )),
            Err(e) => return Err(self.fail(e)),
        }

        let fov = get_stream_property::<f32>(sh, oni::ONI_STREAM_PROPERTY_HORIZONTAL_FOV as i32)
            .and_then(|h| {
                get_stream_property::<f32>(sh, oni::ONI_STREAM_PROPERTY_VERTICAL_FOV as i32)
                    .map(|v| (h, v))
            });
        let (k, warning) = intrinsics_for(mode, fov, self.cfg.intrinsics);
        self.intrinsics = k;
        if let Some(w) = warning {
            self.warn(w);
        }

        // SAFETY: valid stream.
        check("oniStreamStart", unsafe { oni::oniStreamStart(sh) }).map_err(|e| self.fail(e))?;
        stream.started = true;
        self.mapper.reseed();
        self.open = Some(Open {
            stream,
            _device: device,
            callbacks,
        });
        tracing::info!("{}: streaming {mode}", self.name);
        Ok(())
    }

    /// Depth-only work wants registration off (on, depth is warped to the RGB camera).
    fn registration_off(&mut self, dh: oni::OniDeviceHandle) {
        let prop = oni::ONI_DEVICE_PROPERTY_IMAGE_REGISTRATION as i32;
        // SAFETY: valid device.
        if unsafe { oni::oniDeviceIsPropertySupported(dh, prop) } == 0 {
            return;
        }
        let off = oni::OniImageRegistrationMode::ONI_IMAGE_REGISTRATION_OFF;
        // SAFETY: valid device, value of the property's exact size.
        let s = unsafe {
            oni::oniDeviceSetProperty(
                dh,
                prop,
                &off as *const _ as *const c_void,
                std::mem::size_of_val(&off) as i32,
            )
        };
        if let Err(e) = check("oniDeviceSetProperty(IMAGE_REGISTRATION)", s) {
            self.warn(format!("cannot turn image registration off ({e})"));
        }
    }
}

fn not_implemented(e: &OniError) -> bool {
    e.status == oni::OniStatus::ONI_STATUS_NOT_IMPLEMENTED.0
        || e.status == oni::OniStatus::ONI_STATUS_NOT_SUPPORTED.0
}

fn set_stream_property<T: Copy>(
    sh: oni::OniStreamHandle,
    prop: i32,
    v: &T,
) -> Result<(), OniError> {
    // SAFETY: valid stream; the value has exactly the property's size (drivers check it).
    check("oniStreamSetProperty", unsafe {
        oni::oniStreamSetProperty(
            sh,
            prop,
            v as *const T as *const c_void,
            std::mem::size_of::<T>() as i32,
        )
    })
}

fn get_stream_property<T: Copy + Default>(
    sh: oni::OniStreamHandle,
    prop: i32,
) -> Result<T, OniError> {
    let mut v = T::default();
    let mut size = std::mem::size_of::<T>() as i32;
    // SAFETY: valid stream; buffer and size match.
    check("oniStreamGetProperty", unsafe {
        oni::oniStreamGetProperty(sh, prop, &mut v as *mut T as *mut c_void, &mut size)
    })?;
    Ok(v)
}

impl DepthSource for XtionSource {
    fn name(&self) -> &str {
        &self.name
    }

    fn next_frame(&mut self, timeout: Duration, frame: &mut DepthFrame) -> Result<(), SourceError> {
        let Some(open) = &self.open else {
            return Err(SourceError::Disconnected {
                device: self.name.clone(),
                detail: "not open (waiting for a re-plug)".into(),
            });
        };
        let lost = |s: &Self| SourceError::Disconnected {
            device: s.name.clone(),
            detail: "OpenNI2 reported the device disconnected".into(),
        };
        if open.callbacks.state.disconnected.load(Ordering::SeqCst) {
            return Err(lost(self));
        }
        let mut sh = open.stream.h;
        let mut idx = -1;
        let ms = timeout.as_millis().min(i32::MAX as u128) as i32;
        // SAFETY: one valid stream handle in a 1-element array; out-index valid.
        let status = unsafe { oni::oniWaitForAnyStream(&mut sh, 1, &mut idx, ms) };
        if status == oni::OniStatus::ONI_STATUS_TIME_OUT {
            if open.callbacks.state.disconnected.load(Ordering::SeqCst) {
                return Err(lost(self));
            }
            return Err(SourceError::Timeout {
                device: self.name.clone(),
                timeout,
            });
        }
        check("oniWaitForAnyStream", status).map_err(|e| self.fail(e))?;
        let mut fp: *mut oni::OniFrame = ptr::null_mut();
        // SAFETY: the wait said a frame is queued, so this does not block.
        check("oniStreamReadFrame", unsafe {
            oni::oniStreamReadFrame(sh, &mut fp)
        })
        .map_err(|e| self.fail(e))?;
        if fp.is_null() {
            return Err(SourceError::device(
                &self.name,
                "oniStreamReadFrame returned no frame",
            ));
        }
        let guard = FrameRef(fp);
        // SAFETY: a valid frame until `guard` releases it.
        let f = unsafe { &*guard.0 };
        let units = units_of(f.videoMode.pixelFormat).ok_or_else(|| {
            SourceError::device(
                &self.name,
                format!(
                    "frame has non-depth pixel format {}",
                    f.videoMode.pixelFormat.0
                ),
            )
        })?;
        let (w, h, stride) = (
            f.width.max(0) as usize,
            f.height.max(0) as usize,
            f.stride.max(0) as usize,
        );
        let bytes: &[u8] = if f.data.is_null() || f.dataSize <= 0 {
            &[]
        } else {
            // SAFETY: `dataSize` bytes at `data`, valid while the frame is referenced.
            unsafe { std::slice::from_raw_parts(f.data as *const u8, f.dataSize as usize) }
        };
        if !copy_depth_rows(bytes, w, h, stride, frame) {
            return Err(SourceError::device(
                &self.name,
                format!(
                    "frame {} of {w}x{h}, stride {stride} does not fit its {} data bytes",
                    f.frameIndex,
                    bytes.len()
                ),
            ));
        }
        frame.scale_m = units.scale_m();
        let mut k = self.intrinsics;
        if f.croppingEnabled != 0 {
            k.cx -= f64::from(f.cropOriginX);
            k.cy -= f64::from(f.cropOriginY);
        }
        frame.intrinsics = k;
        // Device clock: µs with an arbitrary zero.
        let device_ns = (f.timestamp as i64).saturating_mul(1000);
        drop(guard);
        frame.t = self.mapper.map(device_ns, host_now());
        self.frames += 1;
        Ok(())
    }
}

impl Reopen for XtionSource {
    /// Closes everything but the runtime and opens the configured device again.
    fn reopen(&mut self) -> Result<(), SourceError> {
        self.open = None;
        self.connect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const QVGA30: VideoMode = VideoMode {
        width: 320,
        height: 240,
        fps: 30,
        units: DepthUnits::Mm1,
    };

    #[test]
    fn mode_not_offered_names_the_modes_the_device_has() {
        let want = XtionConfig::default().mode;
        let e = choose_mode(&[QVGA30], want).unwrap_err();
        assert!(
            e.contains("640x480@30 1mm") && e.contains("offers: 320x240@30 1mm"),
            "{e}"
        );
        assert_eq!(choose_mode(&[want, QVGA30], QVGA30), Ok(QVGA30));
        assert!(choose_mode(&[], QVGA30).unwrap_err().contains("none"));
    }

    #[test]
    fn fov_gives_intrinsics_and_a_missing_fov_warns_and_falls_back() {
        let vga = XtionConfig::default().mode;
        let (k, w) = intrinsics_for(vga, Ok((1.0145, 0.7898)), None);
        assert!(w.is_none());
        assert!((k.fx - 575.8).abs() < 0.5 && k.cx == 320.0);
        let err = OniError {
            call: "oniStreamGetProperty",
            status: 2,
            text: String::new(),
        };
        let cfg = Intrinsics {
            fx: 300.0,
            fy: 301.0,
            cx: 160.0,
            cy: 120.0,
        };
        let (k, w) = intrinsics_for(QVGA30, Err(err.clone()), Some(cfg));
        assert_eq!(k, cfg);
        let w = w.unwrap();
        assert!(
            w.contains("field of view")
                && w.contains("NOT_IMPLEMENTED")
                && w.contains("configured"),
            "{w}"
        );
        let (k, w) = intrinsics_for(QVGA30, Err(err), None);
        assert!((k.fx - 287.9).abs() < 0.5, "{}", k.fx);
        assert!(w.unwrap().contains("PS1080"));
        let (_, w) = intrinsics_for(QVGA30, Ok((0.0, f32::NAN)), None);
        assert!(w.unwrap().contains("implausible"));
    }

    #[test]
    fn extended_error_text_is_trimmed_to_one_line() {
        assert_eq!(
            tidy_error_text("\tStream getProperty(1) failed\n\n\tStream getProperty(2) failed\n\n"),
            "Stream getProperty(1) failed; Stream getProperty(2) failed"
        );
        let e = OniError {
            call: "oniDeviceOpen",
            status: 6,
            text: "DeviceOpen: Couldn't open device 'x'".into(),
        };
        assert_eq!(
            e.to_string(),
            "oniDeviceOpen failed: NO_DEVICE (6): DeviceOpen: Couldn't open device 'x'"
        );
    }
}
