//! A sim world (YAML, then a NUL byte, then the PNG it names as `picture`) read by
//! `World::load`, as `tapmap mission --world` reads one.
#![no_main]

#[path = "files.rs"]
mod files;

use libfuzzer_sys::fuzz_target;

fuzz_target!(|bytes: &[u8]| {
    let (yaml, picture) = files::yaml_and_picture(bytes);
    files::write("picture", picture);
    let yaml_path = files::write("world.yaml", yaml);
    if let Ok(world) = tapmap_simulation::World::load(&yaml_path) {
        let _ = world.materials_present();
        let _ = world.true_grid();
    }
});
