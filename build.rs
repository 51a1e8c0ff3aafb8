//! Link flags the system libraries need beyond what their `-sys` crates emit.
//!
//! Debian splits libapriltag's image and array helpers (`image_u8_*`, `zarray_*`) into
//! `libapriltag-utils.so`; `apriltag-sys` links only `libapriltag`, so the link step fails on
//! `image_u8_create_alignment` without this line.

fn main() {
    println!("cargo:rustc-link-lib=dylib=apriltag-utils");
    println!("cargo:rerun-if-changed=build.rs");
}
