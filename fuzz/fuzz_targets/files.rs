//! What the file targets share: the fuzzer's bytes written to files in a folder of this
//! process's own (on tmpfs where there is one), so each parser reads them exactly as it reads a
//! user's files.
use std::path::PathBuf;
use std::sync::OnceLock;

/// This process's folder.
pub fn folder() -> &'static PathBuf {
    static FOLDER: OnceLock<PathBuf> = OnceLock::new();
    FOLDER.get_or_init(|| {
        let base = if std::path::Path::new("/dev/shm").is_dir() {
            PathBuf::from("/dev/shm")
        } else {
            std::env::temp_dir()
        };
        let folder = base.join(format!("tapmap-fuzz-{}", std::process::id()));
        std::fs::create_dir_all(&folder).expect("a folder for the fuzzer's files");
        folder
    })
}

/// Writes `bytes` to `name` in the folder and gives its path.
pub fn write(name: &str, bytes: &[u8]) -> PathBuf {
    let path = folder().join(name);
    std::fs::write(&path, bytes).expect("the fuzzer's file is written");
    path
}

/// A YAML and the picture it names, as one input: the YAML, a NUL byte, the picture's bytes.
#[allow(dead_code)] // not every file target reads a picture
pub fn yaml_and_picture(bytes: &[u8]) -> (&[u8], &[u8]) {
    match bytes.iter().position(|b| *b == 0) {
        Some(at) => (&bytes[..at], &bytes[at + 1..]),
        None => (bytes, &[]),
    }
}
