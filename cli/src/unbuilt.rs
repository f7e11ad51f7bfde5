//! Commands left out of the default build because their dependencies take most of its time:
//! training and evaluation (burn, linfa: the `train` feature) and the ROS bridge (roslibrust:
//! the `ros` feature). Without the feature the command is still listed, and running it says
//! the one command that builds it.

use anyhow::bail;

/// Whatever was typed after the command (kept only to say it back).
#[derive(Debug, clap::Args)]
pub struct NotBuiltArgs {
    #[arg(trailing_var_arg = true, allow_hyphen_values = true, hide = true)]
    pub args: Vec<String>,
}

/// The error for `tapmap <command>` in a build without `feature` (which brings `what`).
pub fn refuse(command: &str, feature: &str, what: &str, args: &[String]) -> anyhow::Result<()> {
    let typed = std::iter::once(command.to_string())
        .chain(args.iter().cloned())
        .collect::<Vec<_>>()
        .join(" ");
    bail!(
        "`tapmap {command}` is not in this build: it needs the `{feature}` feature ({what}), \
         left out of the default build to keep it quick. Run it as\n\n    \
         cargo run --release --features {feature} -- {typed}\n\nor build it once with \
         `cargo build --release --features {feature}` (a few more minutes the first time)"
    )
}

#[cfg(test)]
mod tests {
    #[test]
    fn the_refusal_says_the_command_that_builds_it_with_what_was_typed() {
        let args = ["--data".to_string(), "clips".to_string()];
        let error = super::refuse("train", "train", "burn and linfa", &args).unwrap_err();
        let message = error.to_string();
        assert!(
            message.contains("cargo run --release --features train -- train --data clips"),
            "{message}"
        );
        assert!(message.contains("burn and linfa"), "{message}");
    }
}
