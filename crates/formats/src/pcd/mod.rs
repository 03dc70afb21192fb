//! PCD files (the Point Cloud Library format), read and written compatibly with PCL 1.x.
//!
//! - Reading: header versions .5, .6 and 0.7, any `FIELDS/SIZE/TYPE/COUNT` layout (x, y, z
//!   are taken as float32 from F4 or F8 fields; every other field, padding included, is
//!   skipped), `WIDTH/HEIGHT/POINTS/VIEWPOINT`, and `DATA ascii`, `binary` and
//!   `binary_compressed`. Any malformed input is a [`PcdError`] naming the file and the header
//!   line, data line/column or byte offset; on error the destination cloud is left empty, never
//!   partly filled. Points are in the file's frame and units (metres for maploc's files).
//! - Writing: `VERSION 0.7`, `FIELDS x y z` float32 (and `normal_x normal_y normal_z` with
//!   [`PcdWriter::write_with_normals`]), organized or not, NaN preserved, in any of the three
//!   encodings ([`Encoding::Binary`] by default).
//!
//! [`PcdReader`] and [`PcdWriter`] keep their scratch buffers, so reading or writing one frame
//! after another does not allocate once the buffers have grown; the free functions are the
//! one-shot forms.

mod ascii;
mod binary;
mod error;
mod header;
pub mod lzf;
mod read;
mod write;

use std::fmt;
use std::io::{Read, Write};
use std::path::Path;
use std::str::FromStr;

use maploc_geom::PointCloud;

pub use error::{Location, PcdError, PcdErrorKind};
pub use read::PcdReader;
pub use write::PcdWriter;

/// How the point data is stored after the header (`DATA` line).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Hash)]
pub enum Encoding {
    /// Text, one point per line; `nan` for missing data.
    Ascii,
    /// Packed little-endian records (PCL's `savePCDFileBinary`).
    #[default]
    Binary,
    /// LZF-compressed, field-major (PCL's `savePCDFileBinaryCompressed`).
    BinaryCompressed,
}

impl Encoding {
    /// The `DATA` keyword value.
    pub fn keyword(self) -> &'static str {
        match self {
            Encoding::Ascii => "ascii",
            Encoding::Binary => "binary",
            Encoding::BinaryCompressed => "binary_compressed",
        }
    }
}

impl fmt::Display for Encoding {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.keyword())
    }
}

impl FromStr for Encoding {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "ascii" => Ok(Encoding::Ascii),
            "binary" => Ok(Encoding::Binary),
            "binary_compressed" => Ok(Encoding::BinaryCompressed),
            _ => Err(format!(
                "unknown PCD encoding {s:?}: use ascii, binary or binary_compressed"
            )),
        }
    }
}

/// Reads a PCD file.
pub fn read_pcd(path: impl AsRef<Path>) -> Result<PointCloud, PcdError> {
    let mut cloud = PointCloud::new();
    PcdReader::new().read_into(path, &mut cloud)?;
    Ok(cloud)
}

/// Reads a PCD file into `cloud`, reusing its allocation (empty on error).
pub fn read_pcd_into(path: impl AsRef<Path>, cloud: &mut PointCloud) -> Result<(), PcdError> {
    PcdReader::new().read_into(path, cloud)
}

/// Reads PCD data from `reader`; `name` identifies it in errors.
pub fn read_pcd_from<R: Read>(reader: R, name: &str) -> Result<PointCloud, PcdError> {
    let mut cloud = PointCloud::new();
    PcdReader::new().read_from_into(reader, name, &mut cloud)?;
    Ok(cloud)
}

/// Writes `cloud` to a PCD file at `path` (replaced atomically: written beside it, then renamed).
pub fn write_pcd(
    path: impl AsRef<Path>,
    cloud: &PointCloud,
    encoding: Encoding,
) -> Result<(), PcdError> {
    PcdWriter::new().write(path, cloud, encoding)
}

/// Writes `cloud` as PCD to `writer`; `name` identifies it in errors.
pub fn write_pcd_to<W: Write>(
    writer: W,
    name: &str,
    cloud: &PointCloud,
    encoding: Encoding,
) -> Result<(), PcdError> {
    PcdWriter::new().write_to(writer, name, cloud, encoding)
}
