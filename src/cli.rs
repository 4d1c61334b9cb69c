//! The exit-code policy of the three binaries (`riskshare`, `riskshare-agent`,
//! `riskshare-sim`): 0 on success, 2 when the input was bad (a malformed scenario, an
//! option or value out of range, an unknown agent name), 1 for any other failure (DDS,
//! I/O, a run that could not finish). The error is printed as one line on stderr.

use std::process::ExitCode;

/// An option that is `on` or `off` (`--markers on|off`).
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum Switch {
    /// Enabled.
    On,
    /// Disabled.
    Off,
}

impl Switch {
    /// Whether it is `on`.
    pub fn is_on(self) -> bool {
        self == Switch::On
    }
}

/// Bad input: the run never started because of what the user gave. Exit status 2.
#[derive(Debug)]
pub struct BadInput(pub String);

impl std::fmt::Display for BadInput {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(&self.0)
    }
}

impl std::error::Error for BadInput {}

/// A [`BadInput`] as an `anyhow::Error`.
pub fn bad(msg: impl Into<String>) -> anyhow::Error {
    anyhow::Error::new(BadInput(msg.into()))
}

/// Exit status 2 if `err` is (or wraps) a [`BadInput`], else 1.
pub fn exit_code_of(err: &anyhow::Error) -> u8 {
    if err.chain().any(|e| e.downcast_ref::<BadInput>().is_some()) {
        2
    } else {
        1
    }
}

/// Prints `err` as `<program>: error: ...` on stderr and returns its exit code.
pub fn report(program: &str, result: anyhow::Result<()>) -> ExitCode {
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("{program}: error: {e:#}");
            ExitCode::from(exit_code_of(&e))
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use anyhow::Context;

    #[test]
    fn bad_input_exits_2_even_when_wrapped_in_context_and_other_failures_exit_1() {
        let wrapped: anyhow::Result<()> = Err(bad("scenario.toml: dt: must be > 0"));
        let wrapped = wrapped.context("loading the scenario").unwrap_err();
        assert_eq!(exit_code_of(&wrapped), 2);
        assert_eq!(exit_code_of(&anyhow::anyhow!("DDS failed")), 1);
    }
}
