//! [`PcdWriter`]: a v0.7 XYZ float32 header, then the body in the chosen encoding.

use std::io::Write;
use std::path::Path;

use maploc_geom::PointCloud;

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
        let path = path.as_ref();
        let name = path.display().to_string();
        let io = |action: &'static str| {
            let name = name.clone();
            move |source| PcdError::new(&name, Location::File, PcdErrorKind::Io { action, source })
        };
        self.encode(&name, cloud, encoding)?;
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
        self.encode(name, cloud, encoding)?;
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
        if encoding == Encoding::BinaryCompressed && n * 12 > u32::MAX as u64 {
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
        header::write(&mut self.buf, width, height, vp, encoding)
            .expect("writing to a Vec cannot fail");
        match encoding {
            Encoding::Ascii => ascii::write(&cloud.points, &mut self.buf),
            Encoding::Binary => binary::write_binary(&cloud.points, &mut self.buf),
            Encoding::BinaryCompressed => binary::write_compressed(
                &cloud.points,
                &mut self.buf,
                &mut self.soa,
                self.lzf.get_or_insert_with(Compressor::new),
            ),
        }
        Ok(())
    }
}
