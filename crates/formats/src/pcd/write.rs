//! [`PcdWriter`]: a v0.7 XYZ float32 header, then the body in the chosen encoding.

use std::io::Write;
use std::path::Path;

use maploc_geom::{Point, PointCloud};

use super::error::{Location, PcdError, PcdErrorKind};
use super::lzf::Compressor;
use super::{ascii, binary, header, Encoding};

/// A PCD writer that keeps its output, layout and compression buffers between writes.
#[derive(Default)]
pub struct PcdWriter {
    buf: Vec<u8>,
    soa: Vec<u8>,
    lzf: Option<Compressor>,
}

impl PcdWriter {
    pub fn new() -> Self {
        PcdWriter::default()
    }

    /// Writes `cloud` to `path`. The data goes to a temporary file beside it first, renamed over
    /// `path` when complete, so a failed write never leaves a half-written map behind.
    pub fn write(
        &mut self,
        path: impl AsRef<Path>,
        cloud: &PointCloud,
        encoding: Encoding,
    ) -> Result<(), PcdError> {
        self.write_file(path.as_ref(), cloud, None, encoding)
    }

    /// As [`PcdWriter::write`], with one normal per point as PCL's `normal_x normal_y
    /// normal_z` fields (NaN where a point has none), as `pcl::PointNormal` files have them.
    pub fn write_with_normals(
        &mut self,
        path: impl AsRef<Path>,
        cloud: &PointCloud,
        normals: &[Point],
        encoding: Encoding,
    ) -> Result<(), PcdError> {
        self.write_file(path.as_ref(), cloud, Some(normals), encoding)
    }

    fn write_file(
        &mut self,
        path: &Path,
        cloud: &PointCloud,
        normals: Option<&[Point]>,
        encoding: Encoding,
    ) -> Result<(), PcdError> {
        let name = path.display().to_string();
        let io = |action: &'static str| {
            let name = name.clone();
            move |source| PcdError::new(&name, Location::File, PcdErrorKind::Io { action, source })
        };
        self.encode(&name, cloud, normals, encoding)?;
        let mut tmp_name = path.file_name().unwrap_or_default().to_os_string();
        tmp_name.push(".partial");
        let tmp = path.with_file_name(tmp_name);
        let written = std::fs::File::create(&tmp)
            .map_err(io("cannot create"))
            // No fsync (recorders write a frame every 33 ms): the rename guarantees that a
            // failure or a killed process mid-write leaves no truncated file under `path`;
            // durability against power loss is the filesystem's.
            .and_then(|mut f| f.write_all(&self.buf).map_err(io("cannot write")))
            .and_then(|()| {
                std::fs::rename(&tmp, path).map_err(io("cannot rename the temporary file onto"))
            });
        if written.is_err() {
            let _ = std::fs::remove_file(&tmp);
        }
        written
    }

    /// Writes `cloud` to `writer`; `name` identifies it in errors.
    pub fn write_to<W: Write>(
        &mut self,
        mut writer: W,
        name: &str,
        cloud: &PointCloud,
        encoding: Encoding,
    ) -> Result<(), PcdError> {
        self.encode(name, cloud, None, encoding)?;
        writer
            .write_all(&self.buf)
            .and_then(|()| writer.flush())
            .map_err(|source| {
                PcdError::new(
                    name,
                    Location::File,
                    PcdErrorKind::Io {
                        action: "cannot write",
                        source,
                    },
                )
            })
    }

    /// Encodes the whole file into `self.buf`.
    fn encode(
        &mut self,
        name: &str,
        cloud: &PointCloud,
        normals: Option<&[Point]>,
        encoding: Encoding,
    ) -> Result<(), PcdError> {
        let invalid =
            |what: String| PcdError::new(name, Location::File, PcdErrorKind::InvalidCloud(what));
        let n = cloud.points.len() as u64;
        if n != cloud.width as u64 * cloud.height as u64 {
            return Err(invalid(format!(
                "{n} points but width {} x height {}",
                cloud.width, cloud.height
            )));
        }
        if let Some(normals) = normals.filter(|m| m.len() as u64 != n) {
            return Err(invalid(format!(
                "{} normals for {n} points: give one per point",
                normals.len()
            )));
        }
        let columns: Vec<&[Point]> = std::iter::once(&cloud.points[..]).chain(normals).collect();
        if encoding == Encoding::BinaryCompressed && n * 12 * columns.len() as u64 > u32::MAX as u64
        {
            return Err(invalid(format!(
                "{n} points do not fit binary_compressed's 32-bit sizes: use binary"
            )));
        }
        let vp = &cloud.viewpoint;
        if !(vp.translation.vector.iter().all(|v| v.is_finite())
            && vp.rotation.coords.iter().all(|v| v.is_finite()))
        {
            return Err(invalid("the viewpoint is not finite".into()));
        }
        // An empty cloud is written as PCL does: WIDTH 0, HEIGHT 1.
        let (width, height) = if n == 0 {
            (0, 1)
        } else {
            (cloud.width, cloud.height)
        };
        self.buf.clear();
        header::write(
            &mut self.buf,
            width,
            height,
            vp,
            encoding,
            normals.is_some(),
        )
        .expect("writing to a Vec cannot fail");
        match encoding {
            Encoding::Ascii => ascii::write(&columns, &mut self.buf),
            Encoding::Binary => binary::write_binary(&columns, &mut self.buf),
            Encoding::BinaryCompressed => binary::write_compressed(
                &columns,
                &mut self.buf,
                &mut self.soa,
                self.lzf.get_or_insert_with(Compressor::new),
            ),
        }
        Ok(())
    }
}

#[cfg(test)]
mod normal_tests {
    use super::*;
    use crate::pcd::read_pcd;

    fn sample() -> (PointCloud, Vec<Point>) {
        let cloud =
            PointCloud::from_points(vec![Point::new(1.0, 2.0, 3.0), Point::new(-1.5, 0.25, 8.0)]);
        let normals = vec![
            Point::new(0.0, 0.0, 1.0),
            Point::new(f32::NAN, f32::NAN, f32::NAN),
        ];
        (cloud, normals)
    }

    fn body(bytes: &[u8]) -> (&str, &[u8]) {
        let at = bytes.windows(5).position(|w| w == b"DATA ").unwrap();
        let end = at + bytes[at..].iter().position(|&b| b == b'\n').unwrap() + 1;
        (std::str::from_utf8(&bytes[..end]).unwrap(), &bytes[end..])
    }

    fn f32_at(b: &[u8], i: usize) -> f32 {
        f32::from_le_bytes(b[4 * i..4 * i + 4].try_into().unwrap())
    }

    #[test]
    fn normals_are_written_as_pcl_point_normal_fields_in_every_encoding() {
        let dir = tempfile::tempdir().unwrap();
        let (cloud, normals) = sample();
        for encoding in [
            Encoding::Ascii,
            Encoding::Binary,
            Encoding::BinaryCompressed,
        ] {
            let path = dir.path().join(format!("{}.pcd", encoding.keyword()));
            PcdWriter::new()
                .write_with_normals(&path, &cloud, &normals, encoding)
                .unwrap();
            assert_eq!(
                read_pcd(&path).unwrap().points,
                cloud.points,
                "{encoding:?}"
            );
            let bytes = std::fs::read(&path).unwrap();
            let (header, data) = body(&bytes);
            assert!(header.contains("FIELDS x y z normal_x normal_y normal_z\nSIZE 4 4 4 4 4 4\nTYPE F F F F F F\nCOUNT 1 1 1 1 1 1\n"), "{header}");
            match encoding {
                Encoding::Ascii => {
                    let text = std::str::from_utf8(data).unwrap();
                    assert_eq!(text, "1.0 2.0 3.0 0.0 0.0 1.0\n-1.5 0.25 8.0 nan nan nan\n");
                }
                Encoding::Binary => {
                    assert_eq!(data.len(), 2 * 24);
                    assert_eq!(f32_at(data, 5), 1.0);
                    assert_eq!(f32_at(data, 6), -1.5);
                    assert!(f32_at(data, 9).is_nan());
                }
                Encoding::BinaryCompressed => {
                    let size = u32::from_le_bytes(data[4..8].try_into().unwrap()) as usize;
                    let mut soa = Vec::new();
                    crate::pcd::lzf::decompress(&data[8..], size, &mut soa).unwrap();
                    // Field-major: x x y y z z nx nx ny ny nz nz.
                    assert_eq!(soa.len(), 48);
                    assert_eq!((f32_at(&soa, 1), f32_at(&soa, 10)), (-1.5, 1.0));
                    assert!(f32_at(&soa, 11).is_nan());
                }
            }
        }
    }

    #[test]
    fn a_normal_count_that_is_not_the_point_count_is_refused() {
        let dir = tempfile::tempdir().unwrap();
        let (cloud, normals) = sample();
        let path = dir.path().join("n.pcd");
        let e = PcdWriter::new()
            .write_with_normals(&path, &cloud, &normals[..1], Encoding::Binary)
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("n.pcd") && e.contains("1 normals for 2 points"),
            "{e}"
        );
        assert!(!path.exists());
    }
}
