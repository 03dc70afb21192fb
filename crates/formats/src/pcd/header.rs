//! The PCD header: parsing (versions .5, .6, 0.7, as PCL's `PCDReader::readHeader` accepts
//! them) and writing (v0.7, XYZ float32).
//!
//! PCL's rules, which this follows: blank lines and lines starting with `#` are skipped;
//! `VERSION` is informational; `COLUMNS` is the pre-0.6 name of `FIELDS`; `SIZE`, `TYPE` and
//! `COUNT` default to 4, `F` and 1 (old files omit them); a file without `WIDTH` and `HEIGHT`
//! is an unorganized cloud of `POINTS` points; `VIEWPOINT` defaults to identity; keywords PCL
//! does not know are ignored, as PCL ignores them. Stricter than PCL: lists that disagree in
//! length, sizes that do not exist, and `POINTS != WIDTH x HEIGHT` are errors.

use std::io::Write;

use nalgebra::{Isometry3, Quaternion, Translation3, UnitQuaternion};

use super::error::{Location, PcdError, PcdErrorKind};
use super::Encoding;

/// One `FIELDS` entry.
#[derive(Clone, Debug, PartialEq)]
pub(crate) struct Field {
    pub name: String,
    /// Bytes per element (`SIZE`).
    pub size: u64,
    /// `TYPE`: b'I', b'U' or b'F'.
    pub kind: u8,
    /// Elements per point (`COUNT`).
    pub count: u64,
}

/// Where one of x, y, z lives in a point.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) struct Coord {
    /// Byte offset inside a packed point record (binary); for binary_compressed the field's
    /// array starts at `points * offset`.
    pub offset: u64,
    /// Index among the values of an ascii line.
    pub value_index: usize,
    /// Stored as float64 (`SIZE 8`) rather than float32.
    pub f64: bool,
}

#[derive(Clone, Debug)]
pub(crate) struct Header {
    pub fields: Vec<Field>,
    pub width: u32,
    pub height: u32,
    pub points: u64,
    pub viewpoint: Isometry3<f32>,
    pub data: Encoding,
    /// Byte offset of the first data byte (just after the `DATA` line).
    pub data_offset: usize,
    /// 1-based line number of the `DATA` line.
    pub data_line: usize,
    /// x, y, z.
    pub xyz: [Coord; 3],
    /// Bytes per point: sum of SIZE x COUNT.
    pub point_step: u64,
    /// Values per ascii line: sum of COUNT.
    pub values_per_point: usize,
}

impl Header {
    /// The field name owning ascii value `index` of a line (for error messages).
    pub fn field_of_value(&self, mut index: usize) -> String {
        for f in &self.fields {
            if (index as u64) < f.count {
                return if f.count == 1 {
                    f.name.clone()
                } else {
                    format!("{}[{index}]", f.name)
                };
            }
            index -= f.count as usize;
        }
        "?".into()
    }
}

/// Parses the header at the start of `bytes`. `file` names the source in errors.
pub(crate) fn parse(bytes: &[u8], file: &str) -> Result<Header, PcdError> {
    let err = |line: usize, kind| PcdError::new(file, Location::HeaderLine(line), kind);
    let bad = |line: usize, keyword: &'static str, what: String| {
        err(line, PcdErrorKind::BadValue { keyword, what })
    };

    let mut names: Option<(usize, Vec<String>)> = None;
    let mut sizes: Option<(usize, Vec<u64>)> = None;
    let mut types: Option<(usize, Vec<u8>)> = None;
    let mut counts: Option<(usize, Vec<u64>)> = None;
    let mut width: Option<u32> = None;
    let mut height: Option<u32> = None;
    let mut points: Option<(usize, u64)> = None;
    let mut viewpoint = Isometry3::identity();
    let mut pos = 0usize;
    let mut line_no = 0usize;

    let (data, data_offset, data_line) = loop {
        if pos >= bytes.len() {
            return Err(PcdError::new(file, Location::File, PcdErrorKind::NoData));
        }
        line_no += 1;
        let end = bytes[pos..]
            .iter()
            .position(|&b| b == b'\n')
            .map_or(bytes.len(), |i| pos + i);
        let raw = &bytes[pos..end];
        pos = (end + 1).min(bytes.len());
        let Ok(line) = std::str::from_utf8(raw) else {
            return Err(err(
                line_no,
                PcdErrorKind::NotText(String::from_utf8_lossy(&raw[..raw.len().min(60)]).into()),
            ));
        };
        let mut tokens = line.split_ascii_whitespace();
        let Some(keyword) = tokens.next() else {
            continue;
        };
        if keyword.starts_with('#') {
            continue;
        }
        let values: Vec<&str> = tokens.collect();
        match keyword {
            "VERSION" => {}
            "FIELDS" | "COLUMNS" => {
                if values.is_empty() {
                    return Err(bad(line_no, "FIELDS", "no field names".into()));
                }
                names = Some((line_no, values.iter().map(|s| s.to_string()).collect()));
            }
            "SIZE" => {
                let v = values
                    .iter()
                    .map(|s| {
                        s.parse::<u64>()
                            .map_err(|_| bad(line_no, "SIZE", format!("{s:?} is not a byte count")))
                    })
                    .collect::<Result<Vec<_>, _>>()?;
                sizes = Some((line_no, v));
            }
            "TYPE" => {
                let v = values
                    .iter()
                    .map(|s| match s.as_bytes() {
                        [c @ (b'I' | b'U' | b'F')] => Ok(*c),
                        _ => Err(bad(
                            line_no,
                            "TYPE",
                            format!("{s:?} is not a field type (I, U or F)"),
                        )),
                    })
                    .collect::<Result<Vec<_>, _>>()?;
                types = Some((line_no, v));
            }
            "COUNT" => {
                let v = values
                    .iter()
                    .map(|s| match s.parse::<u64>() {
                        Ok(c) if c >= 1 => Ok(c),
                        _ => Err(bad(
                            line_no,
                            "COUNT",
                            format!("{s:?} is not an element count (1 or more)"),
                        )),
                    })
                    .collect::<Result<Vec<_>, _>>()?;
                counts = Some((line_no, v));
            }
            "WIDTH" => width = Some(single(&values, line_no, "WIDTH", file)?),
            "HEIGHT" => height = Some(single(&values, line_no, "HEIGHT", file)?),
            "POINTS" => {
                points = Some((
                    line_no,
                    single::<u32>(&values, line_no, "POINTS", file)? as u64,
                ))
            }
            "VIEWPOINT" => viewpoint = parse_viewpoint(&values, line_no, file)?,
            "DATA" => {
                let kind = match values.first().copied() {
                    Some("ascii") => Encoding::Ascii,
                    Some("binary") => Encoding::Binary,
                    Some("binary_compressed") => Encoding::BinaryCompressed,
                    other => {
                        return Err(err(
                            line_no,
                            PcdErrorKind::UnsupportedData(other.unwrap_or("").to_owned()),
                        ))
                    }
                };
                break (kind, pos, line_no);
            }
            // PCL ignores keywords it does not know; so do we.
            _ => {}
        }
    };

    let Some((names_line, names)) = names else {
        return Err(PcdError::new(
            file,
            Location::File,
            PcdErrorKind::BadValue {
                keyword: "FIELDS",
                what: "missing (no FIELDS line before DATA)".into(),
            },
        ));
    };
    let n = names.len();
    for (keyword, list) in [
        ("SIZE", sizes.as_ref().map(|(l, v)| (*l, v.len()))),
        ("TYPE", types.as_ref().map(|(l, v)| (*l, v.len()))),
        ("COUNT", counts.as_ref().map(|(l, v)| (*l, v.len()))),
    ] {
        if let Some((line, len)) = list {
            if len != n {
                return Err(bad(line, keyword, format!("{len} values for {n} FIELDS")));
            }
        }
    }

    let mut fields = Vec::with_capacity(n);
    for (i, name) in names.into_iter().enumerate() {
        let size = sizes.as_ref().map_or(4, |(_, v)| v[i]);
        let kind = types.as_ref().map_or(b'F', |(_, v)| v[i]);
        let count = counts.as_ref().map_or(1, |(_, v)| v[i]);
        let valid = match kind {
            b'F' => matches!(size, 4 | 8),
            _ => matches!(size, 1 | 2 | 4 | 8),
        };
        if !valid {
            let line = types
                .as_ref()
                .map(|(l, _)| *l)
                .or(sizes.as_ref().map(|(l, _)| *l))
                .unwrap_or(names_line);
            return Err(err(
                line,
                PcdErrorKind::UnknownFieldType {
                    field: name,
                    type_char: (kind as char).to_string(),
                    size,
                },
            ));
        }
        fields.push(Field {
            name,
            size,
            kind,
            count,
        });
    }

    let mut point_step = 0u64;
    let mut values_per_point = 0usize;
    let mut xyz: [Option<Coord>; 3] = [None; 3];
    for f in &fields {
        if let Some(axis) = ["x", "y", "z"].iter().position(|a| *a == f.name) {
            if xyz[axis].is_some() {
                return Err(err(
                    names_line,
                    PcdErrorKind::BadXyz(format!("field {:?} appears twice", f.name)),
                ));
            }
            if f.kind != b'F' || f.count != 1 {
                return Err(err(
                    names_line,
                    PcdErrorKind::BadXyz(format!(
                        "field {:?} is TYPE {} SIZE {} COUNT {}: x, y and z must be one F 4 or F 8 each",
                        f.name, f.kind as char, f.size, f.count
                    )),
                ));
            }
            xyz[axis] = Some(Coord {
                offset: point_step,
                value_index: values_per_point,
                f64: f.size == 8,
            });
        }
        // Sizes are at most 8 and counts fit u64: overflow needs absurd COUNTs; refuse them.
        point_step = f
            .size
            .checked_mul(f.count)
            .and_then(|b| point_step.checked_add(b))
            .filter(|s| *s <= u32::MAX as u64)
            .ok_or_else(|| bad(names_line, "COUNT", "point record larger than 4 GiB".into()))?;
        values_per_point = values_per_point.saturating_add(f.count as usize);
    }
    let xyz = [
        xyz[0].ok_or(PcdError::new(
            file,
            Location::HeaderLine(names_line),
            PcdErrorKind::MissingField("x"),
        ))?,
        xyz[1].ok_or(PcdError::new(
            file,
            Location::HeaderLine(names_line),
            PcdErrorKind::MissingField("y"),
        ))?,
        xyz[2].ok_or(PcdError::new(
            file,
            Location::HeaderLine(names_line),
            PcdErrorKind::MissingField("z"),
        ))?,
    ];

    // Old files: no WIDTH/HEIGHT (or both 0, PCL's test) means an unorganized cloud of POINTS
    // points; a missing HEIGHT is 1; no POINTS means WIDTH x HEIGHT.
    let points_line = points.map_or(data_line, |(l, _)| l);
    let (width, height, points) = match (width, height, points.map(|(_, p)| p)) {
        (None | Some(0), None | Some(0), Some(p)) => (p as u32, 1, p),
        (Some(w), None, Some(p)) => (w, 1, p),
        (w, h, Some(p)) => (w.unwrap_or(0), h.unwrap_or(0), p),
        (Some(w), h, None) => {
            let h = h.unwrap_or(1);
            (w, h, w as u64 * h as u64)
        }
        (None, _, None) => {
            return Err(PcdError::new(
                file,
                Location::File,
                PcdErrorKind::BadValue {
                    keyword: "POINTS",
                    what: "missing, and no WIDTH either: the point count is unknown".into(),
                },
            ))
        }
    };
    if points != width as u64 * height as u64 {
        return Err(err(
            points_line,
            PcdErrorKind::PointsMismatch {
                points,
                width,
                height,
            },
        ));
    }

    // An empty cloud is unorganized whatever its header says (WIDTH 0 HEIGHT 0).
    let (width, height) = if points == 0 { (0, 1) } else { (width, height) };

    Ok(Header {
        fields,
        width,
        height,
        points,
        viewpoint,
        data,
        data_offset,
        data_line,
        xyz,
        point_step,
        values_per_point,
    })
}

fn single<T: std::str::FromStr>(
    values: &[&str],
    line: usize,
    keyword: &'static str,
    file: &str,
) -> Result<T, PcdError> {
    match values {
        [v] => v.parse().map_err(|_| {
            PcdError::new(
                file,
                Location::HeaderLine(line),
                PcdErrorKind::BadValue {
                    keyword,
                    what: format!("{v:?} is not a non-negative integer (at most 4294967295)"),
                },
            )
        }),
        _ => Err(PcdError::new(
            file,
            Location::HeaderLine(line),
            PcdErrorKind::BadValue {
                keyword,
                what: format!("expected one value, found {}", values.len()),
            },
        )),
    }
}

/// `VIEWPOINT tx ty tz qw qx qy qz` (translation, then a Hamilton quaternion w first).
fn parse_viewpoint(values: &[&str], line: usize, file: &str) -> Result<Isometry3<f32>, PcdError> {
    let bad = |what: String| {
        PcdError::new(
            file,
            Location::HeaderLine(line),
            PcdErrorKind::BadValue {
                keyword: "VIEWPOINT",
                what,
            },
        )
    };
    if values.len() != 7 {
        return Err(bad(format!(
            "expected 7 values (tx ty tz qw qx qy qz), found {}",
            values.len()
        )));
    }
    let mut v = [0f32; 7];
    for (slot, s) in v.iter_mut().zip(values) {
        *slot = s
            .parse::<f32>()
            .ok()
            .filter(|x| x.is_finite())
            .ok_or_else(|| bad(format!("{s:?} is not a finite number")))?;
    }
    let q = Quaternion::new(v[3], v[4], v[5], v[6]);
    let norm = q.norm();
    if norm.is_nan() || norm <= 1e-6 {
        return Err(bad("the rotation quaternion is zero".into()));
    }
    // Keep a unit quaternion's bits exactly as written, so write -> read round trips.
    let rotation = if (norm - 1.0).abs() < 1e-5 {
        UnitQuaternion::new_unchecked(q)
    } else {
        UnitQuaternion::from_quaternion(q)
    };
    Ok(Isometry3::from_parts(
        Translation3::new(v[0], v[1], v[2]),
        rotation,
    ))
}

/// Writes a v0.7 header for an XYZ float32 cloud (PCL's own layout and key order), with
/// PCL's `normal_x normal_y normal_z` float32 fields after x y z when `normals` is set.
pub(crate) fn write<W: Write>(
    w: &mut W,
    width: u32,
    height: u32,
    viewpoint: &Isometry3<f32>,
    data: Encoding,
    normals: bool,
) -> std::io::Result<()> {
    let t = viewpoint.translation.vector;
    let q = viewpoint.rotation.quaternion();
    let points = width as u64 * height as u64;
    let (fields, size, kind, count) = if normals {
        (
            "x y z normal_x normal_y normal_z",
            "4 4 4 4 4 4",
            "F F F F F F",
            "1 1 1 1 1 1",
        )
    } else {
        ("x y z", "4 4 4", "F F F", "1 1 1")
    };
    write!(
        w,
        "# .PCD v0.7 - Point Cloud Data file format\n\
         VERSION 0.7\n\
         FIELDS {fields}\n\
         SIZE {size}\n\
         TYPE {kind}\n\
         COUNT {count}\n\
         WIDTH {width}\n\
         HEIGHT {height}\n\
         VIEWPOINT {} {} {} {} {} {} {}\n\
         POINTS {points}\n\
         DATA {}\n",
        t.x,
        t.y,
        t.z,
        q.w,
        q.i,
        q.j,
        q.k,
        data.keyword()
    )
}
