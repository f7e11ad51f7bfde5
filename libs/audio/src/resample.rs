//! Sample-rate conversion of a whole recording with rubato's synchronous FFT resampler (fixed
//! ratio, no audible artefacts), with the resampler's delay removed so the output lines up with
//! the input in time.

use rubato::{FftFixedIn, Resampler};

#[derive(Debug, thiserror::Error)]
pub enum ResampleError {
    #[error("cannot resample {from_hz} Hz to {to_hz} Hz: {reason}")]
    Rates {
        from_hz: u32,
        to_hz: u32,
        reason: String,
    },
    #[error("resampling failed: {0}")]
    Process(String),
}

/// Input frames per resampler call.
const CHUNK_IN: usize = 1024;

/// Converts every channel (all of one length) from `from_hz` to `to_hz`. The output has
/// `round(len × to / from)` samples per channel.
pub fn resample(
    channels: &[Vec<f32>],
    from_hz: u32,
    to_hz: u32,
) -> Result<Vec<Vec<f32>>, ResampleError> {
    if from_hz == to_hz || channels.is_empty() {
        return Ok(channels.to_vec());
    }
    // rubato panics when its FFT overflows; such samples are refused here instead.
    if let Some(reason) = channels
        .iter()
        .find_map(|channel| crate::wav::unusable_sample(channel))
    {
        return Err(ResampleError::Process(format!("the recording {reason}")));
    }
    let len = channels[0].len();
    let wanted =
        ((len as u64 * to_hz as u64 + from_hz as u64 / 2) / from_hz.max(1) as u64) as usize;
    let mut resampler = FftFixedIn::<f32>::new(
        from_hz as usize,
        to_hz as usize,
        CHUNK_IN,
        2,
        channels.len(),
    )
    .map_err(|e| ResampleError::Rates {
        from_hz,
        to_hz,
        reason: e.to_string(),
    })?;
    let delay = resampler.output_delay();
    let mut out: Vec<Vec<f32>> =
        vec![Vec::with_capacity(wanted + delay + CHUNK_IN); channels.len()];
    let process_error = |e: rubato::ResampleError| ResampleError::Process(e.to_string());
    let mut position = 0;
    while position < len {
        let next = resampler.input_frames_next();
        let chunk: Vec<&[f32]> = channels
            .iter()
            .map(|c| &c[position..(position + next).min(len)])
            .collect();
        let produced = if position + next <= len {
            resampler.process(&chunk, None).map_err(process_error)?
        } else {
            resampler
                .process_partial(Some(&chunk), None)
                .map_err(process_error)?
        };
        for (o, p) in out.iter_mut().zip(produced) {
            o.extend(p);
        }
        position += next;
    }
    // Flush what the resampler still holds until the delay is covered.
    while out[0].len() < wanted + delay {
        let produced = resampler
            .process_partial::<&[f32]>(None, None)
            .map_err(process_error)?;
        if produced.first().is_none_or(Vec::is_empty) {
            break;
        }
        for (o, p) in out.iter_mut().zip(produced) {
            o.extend(p);
        }
    }
    Ok(out
        .into_iter()
        .map(|c| {
            let mut c: Vec<f32> = c.into_iter().skip(delay).take(wanted).collect();
            c.resize(wanted, 0.0);
            c
        })
        .collect())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sine(freq_hz: f32, rate_hz: u32, len: usize) -> Vec<f32> {
        (0..len)
            .map(|i| (2.0 * std::f32::consts::PI * freq_hz * i as f32 / rate_hz as f32).sin())
            .collect()
    }

    #[test]
    fn a_tone_keeps_its_pitch_level_and_timing_at_the_new_rate() {
        let input = vec![sine(1000.0, 48_000, 48_000), sine(250.0, 48_000, 48_000)];
        let output = resample(&input, 48_000, 22_050).unwrap();
        assert_eq!(output.len(), 2);
        assert_eq!(output[0].len(), 22_050);
        let expected = sine(1000.0, 22_050, 22_050);
        // Away from the edges the output is the same tone, in phase (the delay is removed).
        let worst = output[0][2000..20_000]
            .iter()
            .zip(&expected[2000..20_000])
            .map(|(a, b)| (a - b).abs())
            .fold(0.0f32, f32::max);
        assert!(worst < 1e-2, "worst difference {worst}");
        let expected = sine(250.0, 22_050, 22_050);
        let worst = output[1][2000..20_000]
            .iter()
            .zip(&expected[2000..20_000])
            .map(|(a, b)| (a - b).abs())
            .fold(0.0f32, f32::max);
        assert!(worst < 1e-2, "worst difference {worst}");
    }

    #[test]
    fn the_same_rate_is_a_copy_and_odd_rates_are_refused_clearly() {
        let input = vec![vec![0.5f32; 100]];
        assert_eq!(resample(&input, 22_050, 22_050).unwrap(), input);
        assert!(resample(&input, 0, 22_050).is_err());
    }

    #[test]
    fn samples_that_would_overflow_the_fft_are_refused_not_a_panic() {
        let mut input = vec![vec![0.1f32; 3000]; 2];
        input[1][7] = -2.597e38;
        let error = resample(&input, 44_100, 22_050).unwrap_err().to_string();
        assert!(error.contains("far beyond full scale"), "{error}");
        input[1][7] = f32::NAN;
        assert!(resample(&input, 44_100, 22_050).is_err());
    }
}
