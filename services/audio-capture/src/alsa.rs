//! The hardware tap head: both microphones from a two-channel input (a USB sound card with two
//! microphones) through cpal (ALSA on Linux), the solenoid fired [`PRE_TRIGGER`] after the
//! recording starts. Feature `alsa` (needs Debian's `libasound2-dev` to build).

use std::{
    sync::{Arc, Mutex},
    time::{Duration, Instant},
};

use cpal::traits::{DeviceTrait, HostTrait, StreamTrait};
use tapmap_audio::{CLIP_SAMPLES, CLIP_SAMPLE_RATE_HZ};
use tapmap_schemas::TapRequest;

use crate::{
    backend::{Capture, CaptureError, TapHead},
    solenoid::{Solenoid, PRE_TRIGGER},
};

/// How long a tap may take to deliver its samples before the device counts as stalled.
const STALL: Duration = Duration::from_secs(3);

pub struct AlsaHead {
    device: cpal::Device,
    device_name: String,
    config: cpal::StreamConfig,
    solenoid: Box<dyn Solenoid>,
}

impl AlsaHead {
    /// Opens the input device whose name contains `name` (default: the system's default input)
    /// and checks that it records two channels.
    pub fn open(name: Option<&str>, solenoid: Box<dyn Solenoid>) -> Result<Self, CaptureError> {
        let host = cpal::default_host();
        let device = match name {
            Some(wanted) => host
                .input_devices()
                .map_err(|e| CaptureError::Device(format!("cannot list input devices: {e}")))?
                .find(|d| {
                    d.description()
                        .map(|desc| desc.name().contains(wanted))
                        .unwrap_or(false)
                })
                .ok_or_else(|| {
                    CaptureError::Device(format!(
                        "no input device named like {wanted:?} (`arecord -l` lists them)"
                    ))
                })?,
            None => host.default_input_device().ok_or_else(|| {
                CaptureError::Device(
                    "no audio input device: is the sound card plugged in? (`arecord -l`)".into(),
                )
            })?,
        };
        let device_name = device
            .description()
            .map(|d| d.name().to_string())
            .unwrap_or_else(|_| "(unnamed)".into());
        let supported = device
            .default_input_config()
            .map_err(|e| CaptureError::Device(format!("{device_name}: {e}")))?;
        if supported.channels() < 2 {
            return Err(CaptureError::Device(format!(
                "{device_name} records {} channel(s); the tap head needs 2 (front, rear)",
                supported.channels()
            )));
        }
        let config = cpal::StreamConfig {
            channels: supported.channels(),
            sample_rate: supported.sample_rate(),
            buffer_size: cpal::BufferSize::Default,
        };
        Ok(Self {
            device,
            device_name,
            config,
            solenoid,
        })
    }
}

impl TapHead for AlsaHead {
    fn name(&self) -> &'static str {
        "alsa"
    }

    fn tap(&mut self, _request: &TapRequest) -> Result<Capture, CaptureError> {
        let channels = self.config.channels as usize;
        let rate = self.config.sample_rate;
        let frames_needed =
            (CLIP_SAMPLES as u64 * rate as u64).div_ceil(CLIP_SAMPLE_RATE_HZ as u64) as usize;
        let recorded: Arc<Mutex<Vec<f32>>> = Arc::new(Mutex::new(Vec::new()));
        let stream_error: Arc<Mutex<Option<String>>> = Arc::new(Mutex::new(None));
        let sink = Arc::clone(&recorded);
        let errors = Arc::clone(&stream_error);
        let stream = self
            .device
            .build_input_stream::<f32, _, _>(
                self.config,
                move |data: &[f32], _: &cpal::InputCallbackInfo| {
                    sink.lock()
                        .unwrap_or_else(|p| p.into_inner())
                        .extend_from_slice(data);
                },
                move |err| {
                    *errors.lock().unwrap_or_else(|p| p.into_inner()) = Some(err.to_string());
                },
                None,
            )
            .map_err(|e| CaptureError::Device(format!("{}: {e}", self.device_name)))?;
        stream
            .play()
            .map_err(|e| CaptureError::Device(format!("{}: {e}", self.device_name)))?;
        std::thread::sleep(PRE_TRIGGER);
        self.solenoid.fire()?;
        let started = Instant::now();
        loop {
            let frames = recorded.lock().unwrap_or_else(|p| p.into_inner()).len() / channels;
            if frames >= frames_needed {
                break;
            }
            if let Some(err) = stream_error
                .lock()
                .unwrap_or_else(|p| p.into_inner())
                .take()
            {
                return Err(CaptureError::Device(format!("{}: {err}", self.device_name)));
            }
            if started.elapsed() > STALL {
                return Err(CaptureError::Device(format!(
                    "{} delivered {frames} of {frames_needed} frames in {} s: stalled or unplugged",
                    self.device_name,
                    STALL.as_secs()
                )));
            }
            std::thread::sleep(Duration::from_millis(5));
        }
        drop(stream);
        let interleaved = std::mem::take(&mut *recorded.lock().unwrap_or_else(|p| p.into_inner()));
        let mut front = Vec::with_capacity(frames_needed);
        let mut rear = Vec::with_capacity(frames_needed);
        for frame in interleaved.chunks_exact(channels).take(frames_needed) {
            front.push(frame[0]);
            rear.push(frame[1]);
        }
        Ok(Capture {
            sample_rate_hz: rate,
            front,
            rear,
            ground_truth: None,
        })
    }
}
