use serde::{Deserialize, Serialize};

use crate::{
    codec::{Message, MessageKind},
    InvalidMessage, TapContext,
};

/// Mono audio samples, `f32` in -1..1, carried as little-endian bytes (`serde_bytes`: one copy,
/// not one varint per sample).
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(transparent)]
pub struct Samples(#[serde(with = "serde_bytes")] Vec<u8>);

impl Samples {
    pub fn from_f32(samples: &[f32]) -> Self {
        let mut bytes = Vec::with_capacity(samples.len() * 4);
        for sample in samples {
            bytes.extend_from_slice(&sample.to_le_bytes());
        }
        Self(bytes)
    }

    pub fn to_f32(&self) -> Vec<f32> {
        self.0
            .chunks_exact(4)
            .map(|chunk| f32::from_le_bytes([chunk[0], chunk[1], chunk[2], chunk[3]]))
            .collect()
    }

    /// Number of samples.
    pub fn len(&self) -> usize {
        self.0.len() / 4
    }

    pub fn is_empty(&self) -> bool {
        self.0.is_empty()
    }

    pub fn as_bytes(&self) -> &[u8] {
        &self.0
    }

    fn validate(&self, name: &str) -> Result<(), InvalidMessage> {
        if !self.0.len().is_multiple_of(4) {
            return Err(InvalidMessage::new(format!(
                "{name}: {} bytes is not a whole number of f32 samples",
                self.0.len()
            )));
        }
        Ok(())
    }
}

/// Both microphones of one tap, recorded in sync by the tap head.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RawClip {
    pub stamp_ns: u64,
    pub context: TapContext,
    pub sample_rate_hz: u32,
    /// The microphone near the tapper.
    pub front: Samples,
    /// The microphone near the noise (the NLMS reference).
    pub rear: Samples,
}

impl Message for RawClip {
    const KIND: MessageKind = MessageKind::RawClip;

    fn validate(&self) -> Result<(), InvalidMessage> {
        self.context.validate()?;
        self.front.validate("front")?;
        self.rear.validate("rear")?;
        if self.front.len() != self.rear.len() {
            return Err(InvalidMessage::new(format!(
                "front has {} samples, rear {}: the channels must be in sync",
                self.front.len(),
                self.rear.len()
            )));
        }
        if self.sample_rate_hz == 0 {
            return Err(InvalidMessage::new("sample_rate_hz is 0"));
        }
        Ok(())
    }
}

/// The front microphone after noise cancelling.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CleanClip {
    pub stamp_ns: u64,
    pub context: TapContext,
    pub sample_rate_hz: u32,
    pub samples: Samples,
    /// Noise power removed by the denoiser, decibels (positive is quieter).
    pub noise_reduction_db: f32,
}

impl Message for CleanClip {
    const KIND: MessageKind = MessageKind::CleanClip;

    fn validate(&self) -> Result<(), InvalidMessage> {
        self.context.validate()?;
        self.samples.validate("samples")?;
        if self.sample_rate_hz == 0 {
            return Err(InvalidMessage::new("sample_rate_hz is 0"));
        }
        Ok(())
    }
}
