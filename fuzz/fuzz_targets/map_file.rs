//! A map_server map (YAML, then a NUL byte, then the PGM/PNG it names as `picture`) read by
//! `tapmap_mapio::load_map`, as `tapmap plan`, the planner and the sim read one.
#![no_main]

#[path = "files.rs"]
mod files;

use libfuzzer_sys::fuzz_target;

fuzz_target!(|bytes: &[u8]| {
    let (yaml, picture) = files::yaml_and_picture(bytes);
    files::write("picture", picture);
    let yaml_path = files::write("map.yaml", yaml);
    let _ = tapmap_mapio::load_map(&yaml_path);
});
