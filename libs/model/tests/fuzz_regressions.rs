//! Inputs the `model_file` fuzz target found to crash a reader, kept so that they never do
//! again: each must be refused with a reason.

use std::path::Path;

fn found(name: &str) -> Vec<u8> {
    std::fs::read(
        Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("tests/fuzz")
            .join(name),
    )
    .unwrap()
}

/// The shipped model with one constant's shape mutated: broadcasting it against the input
/// asked for more elements than a usize holds ("capacity overflow" in the compiler).
#[test]
fn a_shape_that_multiplies_past_the_bound_is_refused() {
    let bytes = found("broadcast-overflow.onnx");
    let error = tapmap_model::native::Network::from_onnx(&bytes, &[1, 1, 40, 45]).unwrap_err();
    assert!(error.contains("larger than the engine takes"), "{error}");
    let _ = tapmap_model::metadata::read_metadata(&bytes, "broadcast-overflow.onnx");
    let _ = tapmap_model::native::weights::sequential_weights(&bytes);
}
