//! Number files shared by the layouts: whitespace-separated matrices and vectors.

use std::path::Path;

use maploc_geom::Pose;
use nalgebra::{Matrix3, Rotation3, Translation3, UnitQuaternion};

use super::DatasetError;

/// The lines of a text file with their 1-based numbers, blank and `#` lines skipped.
pub(super) fn lines(path: &Path) -> Result<Vec<(usize, String)>, DatasetError> {
    let text = std::fs::read_to_string(path).map_err(|source| DatasetError::Io {
        path: path.to_owned(),
        source,
    })?;
    Ok(text
        .lines()
        .enumerate()
        .map(|(i, l)| (i + 1, l.trim().to_owned()))
        .filter(|(_, l)| !l.is_empty() && !l.starts_with('#'))
        .collect())
}

/// The numbers of one line.
pub(super) fn numbers(path: &Path, line: usize, text: &str) -> Result<Vec<f64>, DatasetError> {
    text.split(|c: char| c.is_ascii_whitespace() || c == ',')
        .filter(|t| !t.is_empty())
        .map(|t| {
            t.parse::<f64>()
                .ok()
                .filter(|v| v.is_finite())
                .ok_or_else(|| DatasetError::Line {
                    path: path.to_owned(),
                    line,
                    what: format!("`{t}` is not a finite number"),
                })
        })
        .collect()
}

/// All numbers of a file, with the line each came from.
pub(super) fn all_numbers(path: &Path) -> Result<Vec<(usize, f64)>, DatasetError> {
    let mut out = Vec::new();
    for (line, text) in lines(path)? {
        out.extend(numbers(path, line, &text)?.into_iter().map(|v| (line, v)));
    }
    Ok(out)
}

/// A rigid pose from a row-major 4x4 matrix; `line` is where the matrix ends (for errors).
/// The rotation must be orthonormal within 1e-3 (rounded files) and is projected onto SO(3).
pub(super) fn pose_from_rows(m: &[f64], path: &Path, line: usize) -> Result<Pose, DatasetError> {
    let bad = |what: String| DatasetError::Line {
        path: path.to_owned(),
        line,
        what,
    };
    if m.len() != 16 {
        return Err(bad(format!(
            "{} numbers: a pose is a 4x4 matrix, 16 numbers row by row",
            m.len()
        )));
    }
    let bottom = [m[12], m[13], m[14], m[15]];
    if bottom
        .iter()
        .zip([0.0, 0.0, 0.0, 1.0])
        .any(|(a, b)| (a - b).abs() > 1e-6)
    {
        return Err(bad(format!("last row {bottom:?} is not [0, 0, 0, 1]")));
    }
    let r = Matrix3::new(m[0], m[1], m[2], m[4], m[5], m[6], m[8], m[9], m[10]);
    let err = (r.transpose() * r - Matrix3::identity()).norm();
    if err > 1e-3 || r.determinant() <= 0.0 {
        return Err(bad(format!(
            "the 3x3 part is not a rotation (|R^T R - I| = {err:.1e}, det = {:.4})",
            r.determinant()
        )));
    }
    let guess = Rotation3::from(UnitQuaternion::from_rotation_matrix(
        &Rotation3::from_matrix_unchecked(r),
    ));
    let rot = Rotation3::from_matrix_eps(&r, f64::EPSILON, 100, guess);
    Ok(Pose::from_parts(
        Translation3::new(m[3], m[7], m[11]),
        UnitQuaternion::from_rotation_matrix(&rot),
    ))
}

/// Reads a file holding one 4x4 matrix (16 numbers over any lines).
pub(super) fn read_pose_file(path: &Path) -> Result<Pose, DatasetError> {
    let nums = all_numbers(path)?;
    let last = nums.last().map_or(1, |n| n.0);
    let m: Vec<f64> = nums.into_iter().map(|n| n.1).collect();
    pose_from_rows(&m, path, last)
}
