//! Generates the boatland MAVLink dialect (boatland.xml, which includes the pinned common.xml,
//! standard.xml and minimal.xml beside it) into OUT_DIR with mavlink-bindgen. No network.
//!
//! Only boatland.xml is given to the generator: its includes are merged into one `boatland`
//! module, so the crate compiles the 34k generated lines once, in one module.

use std::path::PathBuf;

fn main() {
    let manifest = PathBuf::from(std::env::var_os("CARGO_MANIFEST_DIR").expect("CARGO_MANIFEST_DIR"));
    let out = PathBuf::from(std::env::var_os("OUT_DIR").expect("OUT_DIR"));
    let xml = manifest.join("boatland.xml");
    let result = mavlink_bindgen::generate(mavlink_bindgen::XmlDefinitions::Files(vec![xml]), &out)
        .unwrap_or_else(|e| panic!("mavlink-bindgen failed on dialects/boatland.xml: {e}"));
    mavlink_bindgen::format_generated_code(&result);
    mavlink_bindgen::emit_cargo_build_messages(&result);
    // The generator reports boatland.xml only; the included files change the output too.
    for included in ["common.xml", "standard.xml", "minimal.xml"] {
        println!("cargo:rerun-if-changed={}", manifest.join(included).display());
    }
    println!("cargo:rerun-if-changed=build.rs");
}
