//! A deployment profile (`deploy/*.toml`) read and checked as `tapmap up --profile` does:
//! TOML, then every service's arguments parsed by that service's own parser.
#![no_main]

use libfuzzer_sys::fuzz_target;

fuzz_target!(|bytes: &[u8]| {
    if let Ok(text) = std::str::from_utf8(bytes) {
        if let Ok(profile) = toml::from_str::<tapmap::profile::Profile>(text) {
            let _ = profile.check();
        }
    }
});
