//! A model file's three readers on any bytes: the metadata, the native engine's compiler and
//! the weight reader that fine-tuning starts from. None may panic or allocate beyond a bound.
#![no_main]

use libfuzzer_sys::fuzz_target;

fuzz_target!(|bytes: &[u8]| {
    let _ = tapmap_model::metadata::read_metadata(bytes, "fuzz.onnx");
    let _ = tapmap_model::native::Network::from_onnx(bytes, &[1, 1, 40, 45]);
    let _ = tapmap_model::native::weights::sequential_weights(bytes);
});
