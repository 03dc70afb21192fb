//! Generates the raw bindings to OpenNI2's C API with bindgen and links libOpenNI2.
//!
//! Needs `libopenni2-dev`, `pkg-config` and `libclang-dev` (bindgen loads libclang at run time).
//! Without them the crate builds empty, with one warning: `cargo test --workspace` must pass on
//! a machine with only a Rust toolchain. Asking for the bindings (feature `require`, which
//! `maploc-devices/openni2` turns on) without them is one `compile_error!` naming the packages.

use std::env;
use std::path::{Path, PathBuf};

const PACKAGES: &str = "libopenni2-dev libclang-dev pkg-config";

fn main() {
    println!("cargo:rerun-if-changed=wrapper.h");
    println!("cargo:rerun-if-env-changed=LIBCLANG_PATH");
    println!("cargo::rustc-check-cfg=cfg(openni2_sys_no_bindings)");
    let out = PathBuf::from(env::var("OUT_DIR").expect("cargo sets OUT_DIR")).join("bindings.rs");
    if let Err(why) = generate(&out) {
        // The message is for the user; `cargo:warning` must stay on one line.
        println!(
            "cargo:warning=openni2-sys: building without OpenNI2 bindings ({}); for the Xtion \
             (feature `openni2`) install: apt-get install --no-install-recommends {PACKAGES}",
            why.replace('\n', " ")
        );
        println!("cargo:rustc-cfg=openni2_sys_no_bindings");
    }
}

fn generate(out: &Path) -> Result<(), String> {
    let lib = pkg_config::Config::new()
        .atleast_version("2.2")
        .probe("libopenni2") // emits cargo:rustc-link-lib=OpenNI2 on success
        .map_err(|e| {
            // Its message spans many lines; the one that says what is missing is enough.
            let text = e.to_string();
            let why = text
                .lines()
                .map(str::trim)
                .find(|l| l.starts_with("error:") || l.starts_with("Package"))
                .or_else(|| text.lines().map(str::trim).find(|l| !l.is_empty()))
                .unwrap_or("")
                .trim_start_matches("error: ")
                .to_owned();
            format!("pkg-config found no libopenni2 >= 2.2: {why}")
        })?;

    let mut builder = bindgen::Builder::default()
        .header("wrapper.h")
        .parse_callbacks(Box::new(bindgen::CargoCallbacks::new()))
        // The headers are not valid C (see wrapper.h); the oni* functions are extern "C" in
        // C++ mode, so the symbols stay unmangled.
        .clang_args(["-x", "c++", "-std=c++11"]);
    for p in &lib.include_paths {
        builder = builder.clang_arg(format!("-I{}", p.display()));
    }
    let builder = builder
        // Only the C API: without this the platform header drags in stdio/stdlib/unistd.
        .allowlist_function("oni.*")
        .allowlist_type("Oni.*")
        .allowlist_var("ONI_.*")
        // Library-returned values may be outside the known set: newtypes, never Rust enums.
        .default_enum_style(bindgen::EnumVariation::Consts)
        .newtype_enum("Oni(Status|SensorType|PixelFormat|DeviceState|ImageRegistrationMode)")
        .translate_enum_integer_types(true)
        .derive_default(true)
        .layout_tests(true);
    // bindgen panics (rather than returning an error) when it cannot load libclang at all.
    let quiet = std::panic::take_hook();
    std::panic::set_hook(Box::new(|_| {}));
    let generated =
        std::panic::catch_unwind(std::panic::AssertUnwindSafe(move || builder.generate()));
    std::panic::set_hook(quiet);
    let bindings = match generated {
        Ok(Ok(b)) => b,
        Ok(Err(e)) => return Err(format!("bindgen failed on wrapper.h: {e}")),
        Err(_) => return Err("bindgen could not load libclang".to_owned()),
    };
    bindings
        .write_to_file(out)
        .map_err(|e| format!("cannot write {}: {e}", out.display()))
}
