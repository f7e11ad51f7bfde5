//! The audio-capture service (the tap head): tap requests in on `tap/request/<tap_id>`, a
//! [`RawClip`] out, published on `audio/raw/<tap_id>` for recorders and delivered to the
//! denoiser. The request is answered with the mapper's acknowledgement once the tap's
//! observation is stored; a resent request for a finished tap is answered without tapping again.

use std::path::PathBuf;

use tapmap_audio::{SynthParams, CLIP_SAMPLE_RATE_HZ};
use tapmap_runtime::{
    run_stage, typed, wall_clock_ns, CancellationToken, Inbox, RuntimeError, Session, Stage,
    StatusReporter, Work,
};
use tapmap_schemas::{Keys, RawClip, Samples, ServiceState, TapContact, TapRequest};

use crate::{
    backend::{CaptureError, ReplayHead, SimulatedHead, TapHead},
    clip::to_clip,
    solenoid::{NoSolenoid, Solenoid},
};

/// The service's name: its liveliness token is `alive/audio-capture`.
pub const SERVICE: &str = tapmap_schemas::services::AUDIO_CAPTURE;

/// How long the simulated head waits for the simulator to say what the tip met.
const CONTACT_TIMEOUT: std::time::Duration = std::time::Duration::from_secs(3);

#[derive(Debug, thiserror::Error)]
pub enum CaptureServiceError {
    #[error(transparent)]
    Capture(#[from] CaptureError),
    #[error(transparent)]
    Runtime(#[from] RuntimeError),
    #[error("{0}")]
    Args(String),
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum BackendKind {
    /// Synthesised tapping sound of what the simulator says was hit.
    Simulated,
    /// Stereo WAV files from --replay-dir (DIR/<material>/*.wav or DIR/*.wav), at any rate.
    Replay,
    /// A two-channel input device (front, rear microphones) through ALSA; fires --solenoid.
    #[cfg(feature = "alsa")]
    Alsa,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum SolenoidKind {
    None,
    /// A GPIO output line (--gpio-chip, --gpio-line), high for --pulse-ms.
    #[cfg(feature = "gpio")]
    Gpio,
    /// A microcontroller on --serial-port that fires on --serial-command.
    #[cfg(feature = "serial")]
    Serial,
}

#[derive(Debug, Clone, clap::Args)]
pub struct CaptureArgs {
    #[arg(long, value_enum, default_value = "simulated")]
    pub backend: BackendKind,
    /// The folder the replay backend plays from.
    #[arg(long)]
    pub replay_dir: Option<PathBuf>,
    /// Seed of the simulated sound (object size, tap place and noise follow it and the tap id).
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// RMS of the simulated motor noise at the front microphone.
    #[arg(long, default_value_t = SynthParams::default().motor_rms)]
    pub motor_rms: f32,
    /// RMS of the simulated ambient noise at the front microphone.
    #[arg(long, default_value_t = SynthParams::default().ambient_rms)]
    pub ambient_rms: f32,
    /// Simulated room reverberation mix (0: dry).
    #[arg(long, default_value_t = SynthParams::default().reverb)]
    pub reverb: f32,
    /// The input device of the alsa backend (a part of its name; default: the default input).
    #[arg(long)]
    pub device: Option<String>,
    /// What fires the tap.
    #[arg(long, value_enum, default_value = "none")]
    pub solenoid: SolenoidKind,
    #[arg(long, default_value = "/dev/gpiochip0")]
    pub gpio_chip: PathBuf,
    #[arg(long, default_value_t = 17)]
    pub gpio_line: u32,
    /// How long the solenoid is driven, ms.
    #[arg(long, default_value_t = 30)]
    pub pulse_ms: u64,
    #[arg(long, default_value = "/dev/ttyUSB0")]
    pub serial_port: String,
    #[arg(long, default_value_t = 115_200)]
    pub serial_baud: u32,
    /// The bytes sent to fire the solenoid over serial.
    #[arg(long, default_value = "TAP\n")]
    pub serial_command: String,
}

impl Default for CaptureArgs {
    fn default() -> Self {
        let synth = SynthParams::default();
        Self {
            backend: BackendKind::Simulated,
            replay_dir: None,
            seed: 1,
            motor_rms: synth.motor_rms,
            ambient_rms: synth.ambient_rms,
            reverb: synth.reverb,
            device: None,
            solenoid: SolenoidKind::None,
            gpio_chip: PathBuf::from("/dev/gpiochip0"),
            gpio_line: 17,
            pulse_ms: 30,
            serial_port: "/dev/ttyUSB0".into(),
            serial_baud: 115_200,
            serial_command: "TAP\\n".into(),
        }
    }
}

impl CaptureArgs {
    /// Opens the solenoid driver (a missing chip or port is an error at start, not at a tap).
    pub fn open_solenoid(&self) -> Result<Box<dyn Solenoid>, CaptureServiceError> {
        match self.solenoid {
            SolenoidKind::None => Ok(Box::new(NoSolenoid)),
            #[cfg(feature = "gpio")]
            SolenoidKind::Gpio => Ok(Box::new(crate::solenoid::GpioSolenoid::open(
                &self.gpio_chip,
                self.gpio_line,
                std::time::Duration::from_millis(self.pulse_ms),
            )?)),
            #[cfg(feature = "serial")]
            SolenoidKind::Serial => {
                let command = self.serial_command.replace("\\n", "\n");
                Ok(Box::new(crate::solenoid::SerialSolenoid::open(
                    &self.serial_port,
                    self.serial_baud,
                    command.as_bytes(),
                )?))
            }
        }
    }

    pub fn open_head(&self) -> Result<Box<dyn TapHead>, CaptureServiceError> {
        match self.backend {
            BackendKind::Simulated => {
                for (name, value) in [
                    ("--motor-rms", self.motor_rms),
                    ("--ambient-rms", self.ambient_rms),
                    ("--reverb", self.reverb),
                ] {
                    if !(value.is_finite() && value >= 0.0) {
                        return Err(CaptureServiceError::Args(format!(
                            "{name} must be a non-negative number, not {value}"
                        )));
                    }
                }
                let params = SynthParams {
                    motor_rms: self.motor_rms,
                    ambient_rms: self.ambient_rms,
                    reverb: self.reverb,
                    ..SynthParams::default()
                };
                Ok(Box::new(SimulatedHead::new(params, self.seed)))
            }
            BackendKind::Replay => {
                let folder = self.replay_dir.as_ref().ok_or_else(|| {
                    CaptureServiceError::Args("--backend replay needs --replay-dir".into())
                })?;
                Ok(Box::new(ReplayHead::open(folder)?))
            }
            #[cfg(feature = "alsa")]
            BackendKind::Alsa => Ok(Box::new(crate::alsa::AlsaHead::open(
                self.device.as_deref(),
                self.open_solenoid()?,
            )?)),
        }
    }
}

/// Records one tap: the backend's capture, resampled, cut and checked.
pub fn record(
    head: &mut dyn TapHead,
    request: &TapRequest,
) -> Result<(RawClip, Option<String>), CaptureError> {
    let capture = head.tap(request)?;
    let ([front, rear], quality) = to_clip(&capture)?;
    let mut context = request.context.clone();
    if context.ground_truth.is_none() {
        context.ground_truth = capture.ground_truth;
    }
    let clip = RawClip {
        stamp_ns: wall_clock_ns(),
        context,
        sample_rate_hz: CLIP_SAMPLE_RATE_HZ,
        front: Samples::from_f32(&front),
        rear: Samples::from_f32(&rear),
    };
    Ok((clip, quality.problem()))
}

/// The tap head as a pipeline stage: a tap request in, the tap's two-channel clip out.
struct CaptureStage {
    session: Session,
    keys: Keys,
    head: Box<dyn TapHead>,
    failed: u64,
    flagged: u64,
}

impl Stage for CaptureStage {
    type In = TapRequest;
    type Out = RawClip;
    const COUNTER: &'static str = "taps";

    async fn process(&mut self, request: &TapRequest, status: &StatusReporter) -> Work<RawClip> {
        let tap_id = &request.context.tap_id;
        if self.head.needs_contact() && request.context.ground_truth.is_none() {
            match typed::query::<TapRequest, TapContact>(
                &self.session,
                &self.keys.sim_contact(),
                Some(request),
                CONTACT_TIMEOUT,
            )
            .await
            {
                Ok(contact) => self.head.met(&contact),
                Err(RuntimeError::Refused { reason, .. }) => {
                    tracing::warn!("tap {tap_id}: the simulator refused it: {reason}");
                    return Work::Refuse(format!("the simulator refused the tap: {reason}"));
                }
                Err(err) => {
                    // Unanswered, the sender resends it: by then the sim may be back.
                    tracing::warn!("tap {tap_id}: no contact from the simulator ({err})");
                    return Work::Unanswered;
                }
            }
        }
        let (clip, problem) = match record(self.head.as_mut(), request) {
            Ok(recorded) => recorded,
            Err(err) => {
                self.failed += 1;
                tracing::error!("tap {tap_id}: {err}");
                status.set_counter("failed", self.failed);
                status
                    .set_state(ServiceState::Degraded, format!("tap {tap_id}: {err}"))
                    .await;
                return Work::Refuse(format!("tap failed: {err}"));
            }
        };
        match &problem {
            Some(problem) => {
                self.flagged += 1;
                tracing::warn!("tap {tap_id}: {problem}");
                status.set_counter("flagged", self.flagged);
                status
                    .set_state(ServiceState::Degraded, format!("tap {tap_id}: {problem}"))
                    .await;
            }
            None => {
                let detail = format!("{} backend", self.head.name());
                status.set_state(ServiceState::Ready, detail).await
            }
        }
        if let Err(err) = typed::put(&self.session, &self.keys.audio_raw(tap_id), &clip).await {
            tracing::warn!("raw clip {tap_id} not published: {err}");
        }
        Work::PassOn {
            key: self.keys.denoise(tap_id),
            next: clip,
        }
    }
}

pub async fn run(
    session: Session,
    keys: Keys,
    args: CaptureArgs,
    shutdown: CancellationToken,
) -> Result<(), CaptureServiceError> {
    let head = args.open_head()?;
    tracing::info!("tap head: {} backend", head.name());
    let inbox = Inbox::<TapRequest>::declare(&session, &keys.tap_request_all()).await?;
    let status = StatusReporter::start(&session, &keys, SERVICE).await?;
    status
        .set_state(ServiceState::Ready, format!("{} backend", head.name()))
        .await;
    let mut stage = CaptureStage {
        session: session.clone(),
        keys,
        head,
        failed: 0,
        flagged: 0,
    };
    run_stage(&session, inbox, &status, &mut stage, &shutdown).await?;
    Ok(())
}
