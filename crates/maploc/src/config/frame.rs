//! `[frame]`: the filter chain applied to every camera frame before registration.

use maploc_cloud::filters::FilterChainParams;
use serde::{Deserialize, Serialize};

/// `[frame]`: a `FilterChainParams`; the default is the cloud crate's fast frame chain (NaN,
/// image-space edge filter, voxel 0.05 m).
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(transparent)]
pub struct FrameConfig {
    pub chain: FilterChainParams,
}
