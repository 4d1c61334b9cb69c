//! Writes the seed corpora of the fuzz targets (`fuzz/`): one valid encoding per CDR
//! message type, the shipped scenarios and a valid snapshot. Run from the repository
//! root: `cargo run --release --example fuzz_seeds` (see fuzz/README.md).

#[path = "../tests/support/fuzz_checks.rs"]
mod fuzz_checks;

use anyhow::Context;
use std::path::Path;

fn write(dir: &Path, name: &str, bytes: &[u8]) -> anyhow::Result<()> {
    std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    let path = dir.join(name);
    std::fs::write(&path, bytes).with_context(|| format!("writing {}", path.display()))
}

fn main() -> anyhow::Result<()> {
    let root = Path::new("fuzz/seeds");
    // A sample named `target:variant` is a second valid encoding for `target`.
    for (name, _, bytes) in fuzz_checks::cdr_samples() {
        let (target, file) = match name.split_once(':') {
            Some((target, variant)) => (target, format!("valid_{variant}")),
            None => (name, "valid".to_string()),
        };
        write(&root.join(target), &file, &bytes)?;
    }
    for scenario in ["swap6", "ramp_merge"] {
        let src = format!("scenarios/{scenario}.toml");
        let text = std::fs::read(&src).with_context(|| format!("reading {src}"))?;
        write(&root.join("scenario_toml"), scenario, &text)?;
    }
    write(
        &root.join("snapshot_json"),
        "three_agents",
        fuzz_checks::SNAPSHOT.as_bytes(),
    )?;
    println!("seed corpora written under {}", root.display());
    Ok(())
}
