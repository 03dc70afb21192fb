//! The seams the rest of the system uses: an IMU source yields body-frame samples, a depth
//! source fills caller-owned depth frames. Real devices, traces and recorded sequences all
//! implement them.

use std::time::Duration;

use maploc_geom::{DepthFrame, ImuSample, Intrinsics, MonoTime};

use crate::error::SourceError;

/// Timestamped IMU samples in the body frame (x forward, y left, z up), SI units as ROS
/// `imu/data_raw` (specific force m/s^2, +9.81 up at rest; gyro rad/s right-handed; mag gauss).
pub trait ImuSource: Send {
    /// Names the unit in messages (kind, VID:PID, serial or file).
    fn name(&self) -> &str;
    /// The next sample, waiting at most about `timeout` for the device.
    fn next_sample(&mut self, timeout: Duration) -> Result<ImuSample, SourceError>;
}

/// Depth frames stamped on the host monotonic clock.
pub trait DepthSource: Send {
    fn name(&self) -> &str;
    /// Fills `frame` (caller-owned, typically from a [`FramePool`]) with the next frame.
    /// `frame.data` is resized only when the resolution changes, so a reused buffer of the
    /// right size is never reallocated.
    fn next_frame(&mut self, timeout: Duration, frame: &mut DepthFrame) -> Result<(), SourceError>;
}

/// A source that can be closed and opened again after a disconnect (the real devices, and
/// traces that contain a re-attach). Re-opening re-sends the device configuration.
pub trait Reopen {
    fn reopen(&mut self) -> Result<(), SourceError>;
}

/// A small fixed set of depth-frame buffers, allocated once: the reader takes one, fills it,
/// hands it on; the consumer gives it back. When all are out, `take` returns `None` and the
/// caller drops the oldest frame instead of allocating.
#[derive(Debug)]
pub struct FramePool {
    free: Vec<DepthFrame>,
    capacity: usize,
}

impl FramePool {
    /// `n` buffers of `width x height` pixels.
    pub fn new(n: usize, width: u32, height: u32) -> Self {
        let free = (0..n)
            .map(|_| DepthFrame {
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
            })
            .collect();
        FramePool { free, capacity: n }
    }

    pub fn take(&mut self) -> Option<DepthFrame> {
        self.free.pop()
    }

    /// Returns a buffer; buffers beyond the pool's capacity are dropped (never grows).
    pub fn give_back(&mut self, frame: DepthFrame) {
        if self.free.len() < self.capacity {
            self.free.push(frame);
        }
    }

    pub fn available(&self) -> usize {
        self.free.len()
    }
}

/// Copies a depth image of `width x height` u16 pixels, `stride` bytes per row, little-endian,
/// into `frame.data` (row-major, no padding). Returns `false` (leaving `frame` untouched) when
/// `bytes` is too short for the geometry.
pub fn copy_depth_rows(
    bytes: &[u8],
    width: usize,
    height: usize,
    stride: usize,
    frame: &mut DepthFrame,
) -> bool {
    let row_bytes = width * 2;
    if stride < row_bytes || height == 0 {
        return height == 0 && width == 0;
    }
    let needed = (height - 1) * stride + row_bytes;
    if bytes.len() < needed {
        return false;
    }
    frame.data.resize(width * height, 0);
    for r in 0..height {
        let row = &bytes[r * stride..r * stride + row_bytes];
        let dst = &mut frame.data[r * width..(r + 1) * width];
        for (d, px) in dst.iter_mut().zip(row.chunks_exact(2)) {
            *d = u16::from_le_bytes([px[0], px[1]]);
        }
    }
    frame.width = width as u32;
    frame.height = height as u32;
    true
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn pool_never_grows_and_hands_out_preallocated_buffers() {
        let mut pool = FramePool::new(2, 4, 3);
        let a = pool.take().unwrap();
        let b = pool.take().unwrap();
        assert!(pool.take().is_none());
        assert_eq!(a.data.len(), 12);
        pool.give_back(a);
        pool.give_back(b.clone());
        pool.give_back(b);
        assert_eq!(pool.available(), 2);
    }

    #[test]
    fn rows_are_copied_without_the_stride_padding() {
        // 2x2 image, stride 6 bytes (2 bytes padding per row).
        let bytes = [1, 0, 2, 0, 0xff, 0xff, 3, 0, 0x10, 0x27, 0xff, 0xff];
        let mut pool = FramePool::new(1, 2, 2);
        let mut f = pool.take().unwrap();
        let ptr = f.data.as_ptr();
        assert!(copy_depth_rows(&bytes, 2, 2, 6, &mut f));
        assert_eq!(f.data, vec![1, 2, 3, 10000]);
        assert_eq!(ptr, f.data.as_ptr(), "a right-sized buffer is reused");
        assert!(!copy_depth_rows(&bytes[..9], 2, 2, 6, &mut f));
        assert!(
            !copy_depth_rows(&bytes, 4, 2, 6, &mut f),
            "stride shorter than a row"
        );
    }
}
