//! `[localizer]`: mode, noise model, gates, re-acquisition (embeds
//! `maploc_fusion::LocalizerParams`; the rig extrinsic and time offset come from `[camera]`).

pub use maploc_fusion::LocalizerParams as LocalizerConfig;
