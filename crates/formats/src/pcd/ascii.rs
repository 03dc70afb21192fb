//! `DATA ascii`: one point per line, the values of all fields separated by blanks, `nan` for
//! missing data (as PCL writes it).
//!
//! Stricter than PCL, which silently skips lines with the wrong number of values and reads
//! unparsable numbers as 0: both are errors here, with line and column.

use maploc_geom::Point;

use super::error::{Location, PcdError, PcdErrorKind};
use super::header::Header;

/// Reads `h.points` points from the ascii body of `bytes` (the whole file) into `out`.
pub(crate) fn read(
    bytes: &[u8],
    h: &Header,
    file: &str,
    out: &mut Vec<Point>,
) -> Result<(), PcdError> {
    // Do not trust POINTS for the allocation: each point takes at least two bytes.
    let body = &bytes[h.data_offset.min(bytes.len())..];
    out.reserve((h.points as usize).min(body.len() / 2));
    let mut line_no = h.data_line;
    let mut read = 0u64;
    let mut coords = [0f32; 3];
    for raw in body.split(|&b| b == b'\n') {
        line_no += 1;
        let err = |column: usize, kind| {
            PcdError::new(
                file,
                Location::Line {
                    line: line_no,
                    column,
                },
                kind,
            )
        };
        let Ok(line) = std::str::from_utf8(raw) else {
            return Err(err(
                1,
                PcdErrorKind::NotText(String::from_utf8_lossy(&raw[..raw.len().min(60)]).into()),
            ));
        };
        if line.trim_ascii().is_empty() {
            continue;
        }
        if read == h.points {
            return Err(err(1, PcdErrorKind::TooManyLines(h.points)));
        }
        let mut found = 0usize;
        for token in line.split_ascii_whitespace() {
            // Byte column of the token, 1-based: tokens are subslices of `line`.
            let column = token.as_ptr() as usize - line.as_ptr() as usize + 1;
            if found == h.values_per_point {
                return Err(err(
                    column,
                    PcdErrorKind::WrongValueCount {
                        expected: h.values_per_point,
                        found: line.split_ascii_whitespace().count(),
                    },
                ));
            }
            let not_a_number = || {
                err(
                    column,
                    PcdErrorKind::NotANumber {
                        value: token.chars().take(40).collect(),
                        field: h.field_of_value(found),
                    },
                )
            };
            if let Some(axis) = h.xyz.iter().position(|c| c.value_index == found) {
                coords[axis] = if h.xyz[axis].f64 {
                    token.parse::<f64>().map_err(|_| not_a_number())? as f32
                } else {
                    token.parse::<f32>().map_err(|_| not_a_number())?
                };
            } else if token.parse::<f64>().is_err() {
                // Skipped fields are still checked: a garbled line is not silently accepted.
                return Err(not_a_number());
            }
            found += 1;
        }
        if found != h.values_per_point {
            return Err(err(
                line.trim_end().len() + 1,
                PcdErrorKind::WrongValueCount {
                    expected: h.values_per_point,
                    found,
                },
            ));
        }
        out.push(Point::new(coords[0], coords[1], coords[2]));
        read += 1;
    }
    if read != h.points {
        return Err(PcdError::new(
            file,
            Location::Line {
                line: line_no,
                column: 1,
            },
            PcdErrorKind::TooFewLines {
                expected: h.points,
                found: read,
            },
        ));
    }
    Ok(())
}

/// Appends one `x y z` line per point to `buf`.
pub(crate) fn write(columns: &[&[Point]], buf: &mut Vec<u8>) {
    use std::io::Write;
    for i in 0..columns.first().map_or(0, |c| c.len()) {
        for (j, c) in columns.iter().enumerate() {
            let p = c[i];
            for (k, v) in [p.x, p.y, p.z].into_iter().enumerate() {
                if j + k > 0 {
                    buf.push(b' ');
                }
                write_value(buf, v);
            }
        }
        buf.push(b'\n');
    }

    fn write_value(buf: &mut Vec<u8>, v: f32) {
        if v.is_nan() {
            // PCL reads NaN only as `nan`; Rust would print `NaN`.
            buf.extend_from_slice(b"nan");
        } else {
            // Debug is Rust's shortest round-trip form (exponent for tiny/huge values), which
            // C++ streams parse; `inf`/`-inf` are read by PCL's atof fallback.
            let _ = write!(buf, "{v:?}");
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn written_values_round_trip_and_use_pcl_nan() {
        let pts = [
            Point::new(f32::NAN, -0.0, 1e-30),
            Point::new(f32::INFINITY, f32::MIN_POSITIVE / 4.0, 3.4e38),
        ];
        let mut buf = Vec::new();
        write(&[&pts], &mut buf);
        let text = String::from_utf8(buf).unwrap();
        assert_eq!(text.lines().next().unwrap(), "nan -0.0 1e-30");
        for (line, p) in text.lines().zip(&pts) {
            let v: Vec<f32> = line.split(' ').map(|s| s.parse().unwrap()).collect();
            for (a, b) in v.iter().zip([p.x, p.y, p.z]) {
                assert!(a.to_bits() == b.to_bits() || (a.is_nan() && b.is_nan()));
            }
        }
    }
}
