//! Errors of map indexing and registration.
//!
//! Only input problems are errors: a registration that runs but cannot be trusted (too few
//! correspondences, divergence) returns a result with a [`crate::StopReason`] instead, so the
//! caller still gets the diagnostics.

use thiserror::Error;

/// Why a map could not be indexed or a frame could not be registered.
#[derive(Debug, Clone, Error, PartialEq)]
pub enum RegisterError {
    /// The map has no finite point (all NaN/inf, or no points at all).
    #[error("map cloud has no finite points ({total} points, all NaN or infinite): load a non-empty map")]
    EmptyMap { total: usize },
    /// The map has too few finite points to estimate normals.
    #[error(
        "map cloud has {finite} finite points; at least {needed} are needed to estimate normals"
    )]
    MapTooSmall { finite: usize, needed: usize },
    /// The source cloud has no finite point.
    #[error("source cloud has no finite points ({total} points, all NaN or infinite): nothing to register")]
    EmptySource { total: usize },
    /// The initial guess contains NaN or infinite numbers.
    #[error("initial guess is not finite (NaN or infinite entries): {what}")]
    NonFiniteInitialGuess { what: &'static str },
    /// A parameter is out of its valid range.
    #[error("invalid registration parameter `{name}` = {value}: {why}")]
    InvalidParameter {
        name: &'static str,
        value: f64,
        why: &'static str,
    },
    /// The SVD (Kabsch/Umeyama) step saw correspondences that do not fix a rotation
    /// (all points collinear or coincident).
    #[error("degenerate SVD at iteration {iteration}: the {count} correspondences are collinear or coincident (singular values {singular_values:?}), so no unique rotation exists")]
    DegenerateSvd {
        iteration: u32,
        count: usize,
        singular_values: [f64; 3],
    },
}
