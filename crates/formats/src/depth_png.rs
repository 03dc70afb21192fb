//! 16-bit greyscale depth PNGs, as Kinect-style datasets store depth (7-Scenes, TUM RGB-D,
//! Redwood) and as the sequence layout's `clouds/cloud_<k>.png` frames are written. PNG keeps
//! samples big-endian; [`DepthImage::data`] holds them as numbers, row-major. What a unit means
//! (mm, 1/5000 m) is the caller's: the image carries raw values only.

use std::fs::File;
use std::io::{BufReader, BufWriter, Read, Write};
use std::path::{Path, PathBuf};

/// A raw depth image: `width * height` values, row-major, 0 = no depth by convention.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct DepthImage {
    pub width: u32,
    pub height: u32,
    pub data: Vec<u16>,
}

/// A depth PNG could not be read or written; every variant names the file.
#[derive(Debug, thiserror::Error)]
pub enum DepthPngError {
    #[error("{}: {action}: {source}", path.display())]
    Io {
        path: PathBuf,
        action: &'static str,
        #[source]
        source: std::io::Error,
    },
    #[error("{}: not a readable PNG ({what}): the file is damaged or not a PNG", path.display())]
    Decode { path: PathBuf, what: String },
    #[error(
        "{}: a {bits}-bit {color} PNG; depth images must be 16-bit greyscale \
         (one channel, no palette)",
        path.display()
    )]
    NotDepth {
        path: PathBuf,
        bits: u8,
        color: String,
    },
    #[error("{}: cannot encode a {width}x{height} image from {values} values", path.display())]
    Size {
        path: PathBuf,
        width: u32,
        height: u32,
        values: usize,
    },
    #[error("{}: cannot encode PNG: {what}", path.display())]
    Encode { path: PathBuf, what: String },
}

/// Reads a 16-bit greyscale PNG.
pub fn read_depth_png(path: impl AsRef<Path>) -> Result<DepthImage, DepthPngError> {
    let mut image = DepthImage::default();
    read_depth_png_into(path, &mut image)?;
    Ok(image)
}

/// Reads a 16-bit greyscale PNG into `image`, reusing its buffer.
pub fn read_depth_png_into(
    path: impl AsRef<Path>,
    image: &mut DepthImage,
) -> Result<(), DepthPngError> {
    let path = path.as_ref();
    let file = File::open(path).map_err(|source| DepthPngError::Io {
        path: path.to_owned(),
        action: "cannot open",
        source,
    })?;
    read_depth_png_from(BufReader::new(file), path, image)
}

/// Decodes a 16-bit greyscale PNG from `reader`; `path` names it in errors.
pub fn read_depth_png_from(
    reader: impl Read,
    path: &Path,
    image: &mut DepthImage,
) -> Result<(), DepthPngError> {
    let decode = |e: png::DecodingError| match e {
        png::DecodingError::IoError(source) => DepthPngError::Io {
            path: path.to_owned(),
            action: "cannot read",
            source,
        },
        other => DepthPngError::Decode {
            path: path.to_owned(),
            what: other.to_string(),
        },
    };
    let mut png = png::Decoder::new(reader).read_info().map_err(decode)?;
    let info = png.info();
    if info.bit_depth != png::BitDepth::Sixteen || info.color_type != png::ColorType::Grayscale {
        return Err(DepthPngError::NotDepth {
            path: path.to_owned(),
            bits: info.bit_depth as u8,
            color: format!("{:?}", info.color_type).to_lowercase(),
        });
    }
    let mut bytes = vec![0; png.output_buffer_size()];
    let frame = png.next_frame(&mut bytes).map_err(decode)?;
    image.width = frame.width;
    image.height = frame.height;
    image.data.clear();
    image.data.extend(
        bytes[..frame.buffer_size()]
            .chunks_exact(2)
            .map(|b| u16::from_be_bytes([b[0], b[1]])),
    );
    Ok(())
}

/// Writes `image` as a 16-bit greyscale PNG. The data goes to `<name>.partial` first, renamed
/// over `path` when complete, so an interrupted write never leaves a truncated image.
pub fn write_depth_png(path: impl AsRef<Path>, image: &DepthImage) -> Result<(), DepthPngError> {
    let path = path.as_ref();
    let mut tmp_name = path.file_name().unwrap_or_default().to_os_string();
    tmp_name.push(".partial");
    let tmp = path.with_file_name(tmp_name);
    let io = |action: &'static str| {
        move |source| DepthPngError::Io {
            path: path.to_owned(),
            action,
            source,
        }
    };
    let written = File::create(&tmp)
        .map_err(io("cannot create"))
        .and_then(|f| {
            let mut w = BufWriter::new(f);
            write_depth_png_to(&mut w, path, image)?;
            w.flush().map_err(io("cannot write"))
        })
        .and_then(|()| {
            std::fs::rename(&tmp, path).map_err(io("cannot rename the temporary file onto"))
        });
    if written.is_err() {
        let _ = std::fs::remove_file(&tmp);
    }
    written
}

/// Encodes `image` into `writer`; `path` names it in errors.
pub fn write_depth_png_to(
    writer: impl Write,
    path: &Path,
    image: &DepthImage,
) -> Result<(), DepthPngError> {
    let values = image.width as usize * image.height as usize;
    if values != image.data.len() || values == 0 {
        return Err(DepthPngError::Size {
            path: path.to_owned(),
            width: image.width,
            height: image.height,
            values: image.data.len(),
        });
    }
    let encode = |e: png::EncodingError| DepthPngError::Encode {
        path: path.to_owned(),
        what: e.to_string(),
    };
    let mut enc = png::Encoder::new(writer, image.width, image.height);
    enc.set_color(png::ColorType::Grayscale);
    enc.set_depth(png::BitDepth::Sixteen);
    let mut w = enc.write_header().map_err(encode)?;
    let bytes: Vec<u8> = image.data.iter().flat_map(|v| v.to_be_bytes()).collect();
    w.write_image_data(&bytes).map_err(encode)?;
    w.finish().map_err(encode)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn fixture(rel: &str) -> PathBuf {
        Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("../../tests/fixtures")
            .join(rel)
    }

    #[test]
    fn write_then_read_is_identical_across_the_whole_range() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("d.png");
        let mut image = DepthImage {
            width: 7,
            height: 3,
            data: (0..21).map(|i| (i * 3121) as u16).collect(),
        };
        image.data[20] = u16::MAX;
        write_depth_png(&path, &image).unwrap();
        assert_eq!(read_depth_png(&path).unwrap(), image);
        assert!(!dir.path().join("d.png.partial").exists());
    }

    #[test]
    fn reads_a_real_kinect_frame_in_millimetres() {
        let image = read_depth_png(fixture("redwood_livingroom/depth/00000.png")).unwrap();
        assert_eq!((image.width, image.height), (640, 480));
        let valid: Vec<u16> = image.data.iter().copied().filter(|&v| v > 0).collect();
        assert!(valid.len() > 640 * 480 * 8 / 10, "{}", valid.len());
        // A living room seen from ~2 m: millimetres between 0.3 and 8 m.
        assert!(valid.iter().all(|&v| (300..8000).contains(&v)));
    }

    #[test]
    fn damaged_and_wrong_kind_pngs_name_the_file_and_the_problem() {
        let dir = tempfile::tempdir().unwrap();
        let bad = dir.path().join("bad.png");
        std::fs::write(&bad, b"\x89PNG\r\n\x1a\nnot really").unwrap();
        let e = read_depth_png(&bad).unwrap_err().to_string();
        assert!(
            e.contains("bad.png") && e.contains("not a readable PNG"),
            "{e}"
        );

        let rgb = dir.path().join("rgb.png");
        let mut enc = png::Encoder::new(File::create(&rgb).unwrap(), 2, 2);
        enc.set_color(png::ColorType::Rgb);
        enc.set_depth(png::BitDepth::Eight);
        enc.write_header()
            .unwrap()
            .write_image_data(&[0; 12])
            .unwrap();
        let e = read_depth_png(&rgb).unwrap_err().to_string();
        assert!(
            e.contains("rgb.png") && e.contains("8-bit rgb") && e.contains("16-bit"),
            "{e}"
        );

        let e = read_depth_png(dir.path().join("none.png"))
            .unwrap_err()
            .to_string();
        assert!(e.contains("none.png") && e.contains("cannot open"), "{e}");

        let short = DepthImage {
            width: 4,
            height: 4,
            data: vec![0; 3],
        };
        let e = write_depth_png(dir.path().join("s.png"), &short)
            .unwrap_err()
            .to_string();
        assert!(e.contains("s.png") && e.contains("4x4"), "{e}");
    }
}
