//! `DATA binary` (packed little-endian point records, fields in header order) and
//! `DATA binary_compressed` (u32 compressed size, u32 uncompressed size, then one LZF block
//! whose content is field-major: all points' values of the first field, then the second...).
//!
//! As PCL, bytes after the last point are ignored.

use maploc_geom::Point;

use super::error::{Location, PcdError, PcdErrorKind};
use super::header::{Coord, Header};
use super::lzf::{self, Compressor};

/// Reads the packed records of a `DATA binary` body.
pub(crate) fn read_binary(
    bytes: &[u8],
    h: &Header,
    file: &str,
    out: &mut Vec<Point>,
) -> Result<(), PcdError> {
    let start = h.data_offset.min(bytes.len());
    let body = &bytes[start..];
    let needed = h.points * h.point_step;
    if needed > body.len() as u64 {
        let complete = body.len() as u64 / h.point_step.max(1);
        return Err(PcdError::new(
            file,
            Location::Byte((start as u64) + complete * h.point_step),
            PcdErrorKind::Truncated {
                what: format!(
                    "point {complete} of POINTS {} ({}-byte records from byte {start})",
                    h.points, h.point_step
                ),
                needed,
                available: body.len() as u64,
            },
        ));
    }
    let step = h.point_step as usize;
    let n = h.points as usize;
    out.reserve(n);
    if step == 0 {
        // Impossible (x, y, z take at least 12 bytes), kept total for safety.
        return Ok(());
    }
    let [x, y, z] = h.xyz;
    for rec in body[..n * step].chunks_exact(step) {
        out.push(Point::new(
            value(rec, x.offset as usize, x.f64),
            value(rec, y.offset as usize, y.f64),
            value(rec, z.offset as usize, z.f64),
        ));
    }
    Ok(())
}

/// Reads a `DATA binary_compressed` body, decompressing into `scratch`.
pub(crate) fn read_compressed(
    bytes: &[u8],
    h: &Header,
    file: &str,
    out: &mut Vec<Point>,
    scratch: &mut Vec<u8>,
) -> Result<(), PcdError> {
    let start = h.data_offset.min(bytes.len());
    let body = &bytes[start..];
    let at = |offset: usize| Location::Byte((start + offset) as u64);
    if body.len() < 8 {
        return Err(PcdError::new(
            file,
            at(0),
            PcdErrorKind::Truncated {
                what: "the binary_compressed size words".into(),
                needed: 8,
                available: body.len() as u64,
            },
        ));
    }
    let compressed = u32::from_le_bytes([body[0], body[1], body[2], body[3]]) as usize;
    let stored = u32::from_le_bytes([body[4], body[5], body[6], body[7]]) as u64;
    let expected = h.points * h.point_step;
    if stored != expected {
        return Err(PcdError::new(
            file,
            at(4),
            PcdErrorKind::UncompressedSizeMismatch { stored, expected },
        ));
    }
    let block = body[8..].get(..compressed).ok_or_else(|| {
        PcdError::new(
            file,
            at(8),
            PcdErrorKind::Truncated {
                what: "the LZF block".into(),
                needed: compressed as u64,
                available: (body.len() - 8) as u64,
            },
        )
    })?;
    lzf::decompress(block, stored as usize, scratch)
        .map_err(|e| PcdError::new(file, at(8), PcdErrorKind::Lzf(e)))?;

    let n = h.points as usize;
    out.reserve(n);
    // Field-major: field f's array starts at points x (sum of the earlier fields' sizes).
    let column = |c: Coord| {
        let width = if c.f64 { 8 } else { 4 };
        let base = c.offset as usize * n;
        (base, width, c.f64)
    };
    let cols = h.xyz.map(column);
    for i in 0..n {
        let mut p = [0f32; 3];
        for (v, &(base, width, f64)) in p.iter_mut().zip(&cols) {
            *v = value(scratch, base + i * width, f64);
        }
        out.push(Point::new(p[0], p[1], p[2]));
    }
    Ok(())
}

/// One float at byte `at` (in bounds: callers checked the sizes against the header).
#[inline]
fn value(data: &[u8], at: usize, f64: bool) -> f32 {
    if f64 {
        let mut b = [0u8; 8];
        b.copy_from_slice(&data[at..at + 8]);
        f64::from_le_bytes(b) as f32
    } else {
        let mut b = [0u8; 4];
        b.copy_from_slice(&data[at..at + 4]);
        f32::from_le_bytes(b)
    }
}

/// Appends packed `x y z` float32 records.
/// Appends packed records: per point, the x y z of each column in turn (points, then normals).
pub(crate) fn write_binary(columns: &[&[Point]], buf: &mut Vec<u8>) {
    let n = columns.first().map_or(0, |c| c.len());
    buf.reserve(n * 12 * columns.len());
    for i in 0..n {
        for c in columns {
            let p = c[i];
            buf.extend_from_slice(&p.x.to_le_bytes());
            buf.extend_from_slice(&p.y.to_le_bytes());
            buf.extend_from_slice(&p.z.to_le_bytes());
        }
    }
}

/// Appends the size words and the LZF block of a field-major `x... y... z... [nx... ny...
/// nz...]` layout. `soa` is scratch. The caller has checked that the layout fits a u32.
pub(crate) fn write_compressed(
    columns: &[&[Point]],
    buf: &mut Vec<u8>,
    soa: &mut Vec<u8>,
    lzf: &mut Compressor,
) {
    soa.clear();
    soa.reserve(columns.first().map_or(0, |c| c.len()) * 12 * columns.len());
    for c in columns {
        for axis in 0..3 {
            for p in c.iter() {
                soa.extend_from_slice(&p[axis].to_le_bytes());
            }
        }
    }
    let words = buf.len();
    buf.extend_from_slice(&[0; 8]);
    lzf.compress(soa, buf);
    let compressed = (buf.len() - words - 8) as u32;
    buf[words..words + 4].copy_from_slice(&compressed.to_le_bytes());
    buf[words + 4..words + 8].copy_from_slice(&(soa.len() as u32).to_le_bytes());
}
