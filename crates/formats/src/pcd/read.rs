//! [`PcdReader`]: header, then the body in the header's encoding.

use std::io::Read;
use std::path::Path;

use maploc_geom::PointCloud;

use super::error::{Location, PcdError, PcdErrorKind};
use super::{ascii, binary, header, Encoding};

/// A PCD reader that keeps its file and decompression buffers between reads.
#[derive(Default)]
pub struct PcdReader {
    bytes: Vec<u8>,
    scratch: Vec<u8>,
}

impl PcdReader {
    pub fn new() -> Self {
        PcdReader::default()
    }

    /// Reads the file at `path` into `cloud` (empty on error).
    pub fn read_into(
        &mut self,
        path: impl AsRef<Path>,
        cloud: &mut PointCloud,
    ) -> Result<(), PcdError> {
        let path = path.as_ref();
        let name = path.display().to_string();
        cloud.clear();
        let file = std::fs::File::open(path).map_err(|source| {
            PcdError::new(
                &name,
                Location::File,
                PcdErrorKind::Io {
                    action: "cannot open",
                    source,
                },
            )
        })?;
        self.read_from_into(file, &name, cloud)
    }

    /// Reads PCD data from `reader` into `cloud` (empty on error); `name` is used in errors.
    pub fn read_from_into<R: Read>(
        &mut self,
        mut reader: R,
        name: &str,
        cloud: &mut PointCloud,
    ) -> Result<(), PcdError> {
        cloud.clear();
        let mut bytes = std::mem::take(&mut self.bytes);
        bytes.clear();
        let result = match reader.read_to_end(&mut bytes) {
            Ok(_) => self.parse_into(&bytes, name, cloud),
            Err(source) => Err(PcdError::new(
                name,
                Location::File,
                PcdErrorKind::Io {
                    action: "cannot read",
                    source,
                },
            )),
        };
        self.bytes = bytes;
        result
    }

    /// Parses a whole PCD file held in memory into `cloud` (empty on error).
    pub fn parse_into(
        &mut self,
        bytes: &[u8],
        name: &str,
        cloud: &mut PointCloud,
    ) -> Result<(), PcdError> {
        cloud.clear();
        let result = self.parse_points(bytes, name, cloud);
        if result.is_err() {
            cloud.clear();
        }
        result
    }

    fn parse_points(
        &mut self,
        bytes: &[u8],
        name: &str,
        cloud: &mut PointCloud,
    ) -> Result<(), PcdError> {
        let h = header::parse(bytes, name)?;
        let points = &mut cloud.points;
        match h.data {
            Encoding::Ascii => ascii::read(bytes, &h, name, points)?,
            Encoding::Binary => binary::read_binary(bytes, &h, name, points)?,
            Encoding::BinaryCompressed => {
                binary::read_compressed(bytes, &h, name, points, &mut self.scratch)?
            }
        }
        cloud.width = h.width;
        cloud.height = h.height;
        cloud.viewpoint = h.viewpoint;
        Ok(())
    }
}
