//! Point cloud filters. Each PCL filter lives in its own module, which documents the PCL 1.13
//! behaviour it reproduces and where (and why) it deliberately differs:
//! [`nan`] (`removeNaNFromPointCloud`), [`voxel`] (`VoxelGrid`), [`sor`]
//! (`StatisticalOutlierRemoval`), [`ror`] (`RadiusOutlierRemoval`). [`edge`] is our own
//! image-space flying-pixel filter for organized frames, and [`chain`] runs them in the order
//! NaN -> edge -> voxel -> SOR -> ROR.
//!
//! All filters write into a caller-owned output cloud (cleared first, capacity kept), keep the
//! input's viewpoint, and hold their scratch buffers so repeated use does not reallocate.

pub mod chain;
pub mod edge;
pub mod nan;
mod neighbours;
pub mod ror;
pub mod sor;
pub mod voxel;

pub use chain::{
    FilterChain, FilterChainParams, FilterReport, RorParams, SorParams, Step, StepReport,
};
pub use edge::{EdgeFilter, EdgeFilterParams, Neighbourhood};
pub use nan::remove_nan;
pub use ror::RadiusOutlierRemoval;
pub use sor::StatisticalOutlierRemoval;
pub use voxel::VoxelGrid;

/// Invalid filter parameters (from configuration or the command line).
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum FilterError {
    #[error("filter parameter `{field}` = {value}: {rule}")]
    InvalidParameter {
        /// Field path inside [`FilterChainParams`], e.g. `sor.mean_k`.
        field: &'static str,
        value: String,
        rule: &'static str,
    },
}
