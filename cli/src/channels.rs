//! Which channels of a recording are the microphones: the options every command that reads
//! recordings takes (`features`, `classify`, `train`, `eval`).

use tapmap_audio::ChannelPick;

/// The rear microphone's channel, or none.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Rear(pub Option<usize>);

fn parse_rear(text: &str) -> Result<Rear, String> {
    match text {
        "none" => Ok(Rear(None)),
        index => index
            .parse()
            .map(|i| Rear(Some(i)))
            .map_err(|_| format!("{index:?}: a channel index (0, 1, …) or none")),
    }
}

#[derive(Debug, Clone, Copy, clap::Args)]
pub struct ChannelArgs {
    /// The front microphone's channel in the files (0 is the first).
    #[arg(long, default_value_t = 0)]
    pub front: usize,
    /// The rear microphone's channel (the denoiser's reference), or `none`. Mono files have
    /// none: they are used without the denoiser (said once).
    #[arg(long, default_value = "1", value_parser = parse_rear)]
    pub rear: Rear,
}

impl ChannelArgs {
    pub fn pick(&self) -> ChannelPick {
        ChannelPick {
            front: self.front,
            rear: self.rear.0,
        }
    }
}

/// Says what reading the files did to them, on stderr, once for the whole set.
pub fn say_notes(notes: &tapmap_model::input::ReadingNotes, denoise: bool) {
    for line in notes.lines(denoise) {
        eprintln!("{line}");
    }
}

#[cfg(test)]
mod tests {
    use clap::Parser;

    use super::*;

    #[derive(Parser)]
    struct Wrapper {
        #[command(flatten)]
        channels: ChannelArgs,
    }

    #[test]
    fn the_rear_is_an_index_or_none() {
        let parse = |words: &[&str]| {
            Wrapper::try_parse_from(std::iter::once("x").chain(words.iter().copied()))
                .map(|w| w.channels.pick())
        };
        assert_eq!(parse(&[]).unwrap(), ChannelPick::default());
        assert_eq!(
            parse(&["--front", "2", "--rear", "none"]).unwrap(),
            ChannelPick {
                front: 2,
                rear: None
            }
        );
        assert_eq!(parse(&["--rear", "3"]).unwrap().rear, Some(3));
        assert!(parse(&["--rear", "left"]).is_err());
    }
}
