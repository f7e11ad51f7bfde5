//! The MFCC against librosa 0.11's `librosa.feature.mfcc(y=y, sr=22050, n_mfcc=40)` on the
//! clips in `tests/data` (made, with the expected values, by `tests/data/make_mfcc_vectors.py`):
//! every coefficient within 1e-2 absolute.

use std::path::Path;

use tapmap_audio::{Mfcc, MfccSettings};

#[test]
fn mfcc_matches_librosa_within_1e_2() {
    let data = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data");
    let vectors: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(data.join("mfcc_vectors.json")).unwrap())
            .unwrap();
    let mfcc = Mfcc::new(MfccSettings::default()).unwrap();
    let mut checked = 0;
    for (name, expected) in vectors.as_object().unwrap() {
        if name.starts_with('_') {
            continue;
        }
        let clip = tapmap_audio::read_wav(&data.join(format!("{name}.wav"))).unwrap();
        let features = mfcc.compute(&clip.channels[0]).unwrap();
        let frames = expected["frames"].as_u64().unwrap() as usize;
        assert_eq!(features.frames, frames, "{name}: frames");
        let rows = expected["mfcc"].as_array().unwrap();
        assert_eq!(rows.len(), 40);
        let mut worst = 0.0f64;
        for (k, row) in rows.iter().enumerate() {
            for (t, value) in row.as_array().unwrap().iter().enumerate() {
                let difference = (features.get(k, t) as f64 - value.as_f64().unwrap()).abs();
                worst = worst.max(difference);
                assert!(
                    difference < 1e-2,
                    "{name}: coefficient {k} frame {t}: ours {} librosa {value}",
                    features.get(k, t)
                );
            }
        }
        println!("{name}: {frames} frames, worst difference {worst:.2e}");
        checked += 1;
    }
    assert_eq!(checked, 6);
}
