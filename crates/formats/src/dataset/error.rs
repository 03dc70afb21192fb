//! [`DatasetError`]: what is wrong with a dataset folder, naming the file, line or frame.

use std::path::PathBuf;

use crate::depth_png::DepthPngError;
use crate::tum::TumError;

#[derive(Debug, thiserror::Error)]
pub enum DatasetError {
    #[error("{}: {source}", path.display())]
    Io {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    #[error("{}: {what} is missing", path.display())]
    Missing { path: PathBuf, what: &'static str },
    #[error("{}:{line}: {what}", path.display())]
    Line {
        path: PathBuf,
        line: usize,
        what: String,
    },
    #[error("{}: {what}", path.display())]
    File { path: PathBuf, what: String },
    #[error("frame {frame}: {source}")]
    Depth {
        frame: u64,
        #[source]
        source: DepthPngError,
    },
    #[error(transparent)]
    Tum(#[from] TumError),
    #[error(
        "{}: cannot tell the layout ({}): give it with --layout (7scenes: a seq-NN/ folder with frame-000000.pose.txt; split: \
         camera-intrinsics.txt; tum: depth.txt; redwood: trajectory.log)",
        dir.display(),
        if found.is_empty() { "no marker file".to_string() } else { format!("markers of {}", found.join(" and ")) }
    )]
    Layout {
        dir: PathBuf,
        found: Vec<&'static str>,
    },
    #[error("{}: no {layout} frames found", dir.display())]
    Empty { dir: PathBuf, layout: &'static str },
}
