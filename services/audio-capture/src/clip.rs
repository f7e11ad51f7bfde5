//! From a capture to the clip the classifier takes: resampled to 22 050 Hz, cut to 22 528
//! samples (45 MFCC frames), and checked for clipping and silence.

use tapmap_audio::{kernels::all_finite, CLIP_SAMPLES, CLIP_SAMPLE_RATE_HZ};

use crate::{
    backend::{Capture, CaptureError},
    resample::resample,
};

/// A sample at or above this magnitude is taken as clipped (full scale is 1.0).
pub const CLIP_LEVEL: f32 = 0.999;
/// A clip whose loudest channel stays below this RMS is silent (a dead or muted microphone).
pub const SILENCE_RMS: f32 = 1e-5;

/// What the checks found in one clip.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct ClipQuality {
    /// Samples at full scale, front and rear.
    pub clipped: [usize; 2],
    /// RMS of front and rear.
    pub rms: [f32; 2],
}

impl ClipQuality {
    pub fn is_clipped(&self) -> bool {
        self.clipped.iter().any(|&n| n > 0)
    }

    /// Either microphone silent (the denoiser needs both).
    pub fn is_silent(&self) -> bool {
        self.rms.iter().any(|&rms| rms < SILENCE_RMS)
    }

    /// A line for the log and the service status, or `None` when the clip is fine.
    pub fn problem(&self) -> Option<String> {
        let names = ["front", "rear"];
        let mut problems = Vec::new();
        for (i, name) in names.iter().enumerate() {
            if self.clipped[i] > 0 {
                problems.push(format!(
                    "{name} microphone clipped on {} samples (lower the gain)",
                    self.clipped[i]
                ));
            }
            if self.rms[i] < SILENCE_RMS {
                problems.push(format!(
                    "{name} microphone silent (RMS {:.1e}: unplugged or muted?)",
                    self.rms[i]
                ));
            }
        }
        (!problems.is_empty()).then(|| problems.join("; "))
    }
}

/// The classifier's clip: (front, rear) at 22 050 Hz, 22 528 samples each.
pub fn to_clip(capture: &Capture) -> Result<([Vec<f32>; 2], ClipQuality), CaptureError> {
    if capture.front.len() != capture.rear.len() {
        return Err(CaptureError::Clip(format!(
            "front has {} samples, rear {}: the microphones are out of sync",
            capture.front.len(),
            capture.rear.len()
        )));
    }
    if !(all_finite(&capture.front) && all_finite(&capture.rear)) {
        return Err(CaptureError::Clip("a sample is not finite".into()));
    }
    let channels = resample(
        &[capture.front.clone(), capture.rear.clone()],
        capture.sample_rate_hz,
        CLIP_SAMPLE_RATE_HZ,
    )
    .map_err(|e| CaptureError::Clip(e.to_string()))?;
    let mut channels = channels.into_iter();
    let (Some(mut front), Some(mut rear)) = (channels.next(), channels.next()) else {
        return Err(CaptureError::Clip("resampling lost a channel".into()));
    };
    if front.len() < CLIP_SAMPLES {
        return Err(CaptureError::Clip(format!(
            "{} samples at {CLIP_SAMPLE_RATE_HZ} Hz after resampling from {} Hz; a clip needs \
             {CLIP_SAMPLES} ({:.3} s)",
            front.len(),
            capture.sample_rate_hz,
            CLIP_SAMPLES as f64 / CLIP_SAMPLE_RATE_HZ as f64
        )));
    }
    front.truncate(CLIP_SAMPLES);
    rear.truncate(CLIP_SAMPLES);
    let quality = ClipQuality {
        clipped: [clipped(&front), clipped(&rear)],
        rms: [rms(&front), rms(&rear)],
    };
    Ok(([front, rear], quality))
}

fn clipped(samples: &[f32]) -> usize {
    samples.iter().filter(|s| s.abs() >= CLIP_LEVEL).count()
}

fn rms(samples: &[f32]) -> f32 {
    let sum: f64 = samples.iter().map(|&s| (s as f64) * (s as f64)).sum();
    (sum / samples.len().max(1) as f64).sqrt() as f32
}

#[cfg(test)]
mod tests {
    use super::*;

    fn capture(rate: u32, len: usize, front: f32, rear: f32) -> Capture {
        Capture {
            sample_rate_hz: rate,
            front: (0..len)
                .map(|i| front * ((i as f32) * 0.05).sin())
                .collect(),
            rear: (0..len).map(|i| rear * ((i as f32) * 0.03).sin()).collect(),
            ground_truth: None,
        }
    }

    #[test]
    fn a_48_khz_capture_becomes_a_22050_hz_clip_of_45_frames() {
        let (clip, quality) = to_clip(&capture(48_000, 50_000, 0.3, 0.1)).unwrap();
        assert_eq!(clip[0].len(), CLIP_SAMPLES);
        assert_eq!(clip[1].len(), CLIP_SAMPLES);
        assert_eq!(quality.problem(), None);
    }

    #[test]
    fn clipping_silence_and_short_captures_are_reported() {
        let (_, quality) = to_clip(&capture(22_050, CLIP_SAMPLES, 1.5, 0.0)).unwrap();
        let problem = quality.problem().unwrap();
        assert!(problem.contains("front microphone clipped"), "{problem}");
        assert!(problem.contains("rear microphone silent"), "{problem}");
        let err = to_clip(&capture(44_100, 30_000, 0.3, 0.3)).unwrap_err();
        assert!(err.to_string().contains("a clip needs 22528"), "{err}");
        let mut out_of_sync = capture(22_050, CLIP_SAMPLES, 0.3, 0.3);
        out_of_sync.rear.pop();
        assert!(to_clip(&out_of_sync).is_err());
    }
}
