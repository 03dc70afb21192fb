//! Generates the raw bindings to OpenNI2's C API with bindgen and links libOpenNI2.
//!
//! Needs `libopenni2-dev`, `pkg-config` and `libclang-dev` (bindgen loads libclang at run time).

use std::env;
use std::path::PathBuf;

fn main() {
    println!("cargo:rerun-if-changed=wrapper.h");
    let lib = match pkg_config::Config::new()
        .atleast_version("2.2")
        .probe("libopenni2")
    {
        Ok(lib) => lib, // emits cargo:rustc-link-lib=OpenNI2
        Err(e) => panic!(
            "openni2-sys: pkg-config could not find libopenni2 >= 2.2 ({e}).\n\
             Install it with: apt-get install --no-install-recommends libopenni2-dev pkg-config libclang-dev\n\
             or build without the `openni2` feature."
        ),
    };

    let mut builder = bindgen::Builder::default()
        .header("wrapper.h")
        .parse_callbacks(Box::new(bindgen::CargoCallbacks::new()))
        // The headers are not valid C (see wrapper.h); the oni* functions are extern "C" in
        // C++ mode, so the symbols stay unmangled.
        .clang_args(["-x", "c++", "-std=c++11"]);
    for p in &lib.include_paths {
        builder = builder.clang_arg(format!("-I{}", p.display()));
    }
    let bindings = builder
        // Only the C API: without this the platform header drags in stdio/stdlib/unistd.
        .allowlist_function("oni.*")
        .allowlist_type("Oni.*")
        .allowlist_var("ONI_.*")
        // Library-returned values may be outside the known set: newtypes, never Rust enums.
        .default_enum_style(bindgen::EnumVariation::Consts)
        .newtype_enum("Oni(Status|SensorType|PixelFormat|DeviceState|ImageRegistrationMode)")
        .translate_enum_integer_types(true)
        .derive_default(true)
        .layout_tests(true)
        .generate()
        .unwrap_or_else(|e| {
            panic!(
                "openni2-sys: bindgen failed on wrapper.h ({e}); it needs libclang \
                 (apt-get install --no-install-recommends libclang-dev) and the C++ standard \
                 headers (libstdc++-12-dev)"
            )
        });
    let out = PathBuf::from(env::var("OUT_DIR").expect("cargo sets OUT_DIR")).join("bindings.rs");
    bindings
        .write_to_file(&out)
        .unwrap_or_else(|e| panic!("openni2-sys: cannot write {}: {e}", out.display()));
}
