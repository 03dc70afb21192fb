//! Raw FFI to OpenNI2's C API (`OniCAPI.h`), generated at build time by bindgen from Debian's
//! `libopenni2-dev` headers, linked against `libOpenNI2`. No safe API here: see
//! `maploc-devices` (feature `openni2`) for the wrapper.
//!
//! Without those packages the crate builds empty (`BINDINGS_AVAILABLE` is false) so that a
//! bare `cargo test --workspace` passes; the `require` feature turns that into a compile error.
//!
//! Named C enums are newtypes over `u32` (`OniStatus::ONI_STATUS_OK`), safe for values the
//! library may return outside the known set. `ONI_API_VERSION_VALUE` is `ONI_API_VERSION`
//! (2002), which bindgen cannot evaluate from its function-like macro.

#![allow(non_upper_case_globals, non_camel_case_types, non_snake_case)]
#![allow(clippy::all)]
#![allow(unsafe_op_in_unsafe_fn)]

#[cfg(all(openni2_sys_no_bindings, feature = "require"))]
compile_error!(
    "openni2-sys: OpenNI2 bindings were not generated (see the build warning); install \
     `apt-get install --no-install-recommends libopenni2-dev libclang-dev pkg-config`, or build \
     without the `openni2` feature"
);

/// Whether this build has the bindings: false where libopenni2 or libclang was missing at
/// build time (the crate is then empty, and `maploc-devices` cannot have its `openni2` feature).
pub const BINDINGS_AVAILABLE: bool = cfg!(not(openni2_sys_no_bindings));

#[cfg(not(openni2_sys_no_bindings))]
include!(concat!(env!("OUT_DIR"), "/bindings.rs"));

#[cfg(all(test, not(openni2_sys_no_bindings)))]
mod tests {
    use super::*;

    #[test]
    fn api_version_and_layouts_match_the_headers() {
        assert_eq!(ONI_API_VERSION_VALUE, 2002);
        assert_eq!(std::mem::size_of::<OniVideoMode>(), 16);
        assert_eq!(std::mem::size_of::<OniFrame>(), 80);
        assert_eq!(OniStatus::ONI_STATUS_TIME_OUT.0, 102);
        assert_eq!(OniPixelFormat::ONI_PIXEL_FORMAT_DEPTH_1_MM.0, 100);
    }

    #[test]
    fn the_library_links_and_reports_its_version() {
        // SAFETY: oniGetVersion takes no arguments and only returns a struct by value.
        let v = unsafe { oniGetVersion() };
        assert_eq!((v.major, v.minor), (2, 2));
    }
}
