//! `riskshare report` and `riskshare riskmap` through their library entry points.

use riskshare::bag::{BagOptions, record_trial};
use riskshare::report::{ReportArgs, RiskmapArgs, cli_report, cli_riskmap};
use riskshare::runner::ControllerKind;
use riskshare::scenario::Scenario;
use std::path::{Path, PathBuf};

const MANIFEST: &str = env!("CARGO_MANIFEST_DIR");

fn map_args(input: PathBuf, out: PathBuf) -> RiskmapArgs {
    RiskmapArgs {
        input,
        at: None,
        out,
        resolution: 100,
        extent: None,
        point_radius: None,
        point_gamma: None,
        velocity_scale: 1.0,
        width: 400,
    }
}

fn png_size(path: &Path) -> (u32, u32) {
    let b = std::fs::read(path).expect("png");
    assert_eq!(&b[1..4], b"PNG", "{} is not a PNG", path.display());
    let be = |k: usize| u32::from_be_bytes([b[k], b[k + 1], b[k + 2], b[k + 3]]);
    (be(16), be(20))
}

#[test]
fn report_writes_the_summary_every_figure_and_the_page() {
    let dir = tempfile::tempdir().expect("tmp");
    let scn = Scenario::from_file(&Path::new(MANIFEST).join("scenarios/swap6.toml"))
        .expect("swap6")
        .with_agents(3)
        .expect("3");
    let mut bags = Vec::new();
    let mut live = Vec::new();
    for (kind, seed) in [
        (ControllerKind::Risk, 2),
        (ControllerKind::Risk, 1),
        (ControllerKind::Equal, 1),
    ] {
        let bag = dir.path().join(format!("{}_{seed}.mcap", kind.name()));
        live.push(record_trial(&bag, &scn, kind, seed, BagOptions::default()).expect("run"));
        bags.push(bag);
    }
    let out = dir.path().join("report");
    cli_report(&ReportArgs {
        bags: bags.clone(),
        out: out.clone(),
    })
    .expect("report");
    let summary: Vec<riskshare::metrics::RunSummary> =
        serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).expect("json"))
            .expect("two groups -> a list");
    assert_eq!(summary.len(), 2);
    assert_eq!(summary[0].controller, "risk");
    assert_eq!(
        summary[0].trials,
        vec![live[1].clone(), live[0].clone()],
        "trials in seed order, equal to the live ones"
    );
    assert_eq!(summary[1].trials, vec![live[2].clone()]);
    for f in [
        "distance.png",
        "shares.png",
        "deviation.png",
        "trajectories.png",
    ] {
        let (w, h) = png_size(&out.join(f));
        assert!(w >= 800 && h >= 400, "{f}: {w}x{h}");
    }
    let md = std::fs::read_to_string(out.join("report.md")).expect("md");
    for link in [
        "summary.json",
        "distance.png",
        "shares.png",
        "deviation.png",
        "trajectories.png",
    ] {
        assert!(
            md.contains(&format!("({link})")),
            "report.md does not link {link}"
        );
    }
    // One bag alone: the summary is the `riskshare run` object, not a list.
    let one = dir.path().join("one");
    cli_report(&ReportArgs {
        bags: vec![bags[0].clone()],
        out: one.clone(),
    })
    .expect("report");
    let s: riskshare::metrics::RunSummary =
        serde_json::from_str(&std::fs::read_to_string(one.join("summary.json")).expect("json"))
            .expect("one group -> an object");
    assert_eq!(s.trials, vec![live[0].clone()]);
}

#[test]
fn riskmap_draws_a_snapshot_and_a_bag_at_a_time() {
    let dir = tempfile::tempdir().expect("tmp");
    let out = dir.path().join("map.png");
    cli_riskmap(&map_args(
        Path::new(MANIFEST).join("docs/riskmap_snapshot.json"),
        out.clone(),
    ))
    .expect("snapshot map");
    let (w, h) = png_size(&out);
    assert!(w > 400 && h > 400, "{w}x{h}");
    let scn =
        Scenario::from_file(&Path::new(MANIFEST).join("scenarios/swap6.toml")).expect("swap6");
    let bag = dir.path().join("b.mcap");
    record_trial(&bag, &scn, ControllerKind::Risk, 1, BagOptions::default()).expect("run");
    let mut args = map_args(bag.clone(), dir.path().join("bag.png"));
    let err = cli_riskmap(&args).expect_err("a bag needs --at");
    assert!(err.to_string().contains("--at"), "{err}");
    args.at = Some(3.0);
    args.extent = Some(vec![-6.0, 6.0, -6.0, 6.0]);
    cli_riskmap(&args).expect("bag map");
    assert!(png_size(&dir.path().join("bag.png")).0 > 400);
}

#[test]
fn riskmap_rejects_bad_options_and_bad_input_with_a_clear_error() {
    let dir = tempfile::tempdir().expect("tmp");
    let snap = Path::new(MANIFEST).join("docs/riskmap_snapshot.json");
    let mut a = map_args(snap.clone(), dir.path().join("m.png"));
    a.resolution = 1;
    assert!(
        cli_riskmap(&a)
            .expect_err("res")
            .to_string()
            .contains("--resolution")
    );
    let mut a = map_args(snap.clone(), dir.path().join("m.png"));
    a.extent = Some(vec![1.0, -1.0, 0.0, 1.0]);
    assert!(
        cli_riskmap(&a)
            .expect_err("extent")
            .to_string()
            .contains("--extent")
    );
    let mut a = map_args(snap, dir.path().join("m.png"));
    a.point_radius = Some(-1.0);
    assert!(
        cli_riskmap(&a)
            .expect_err("radius")
            .to_string()
            .contains("--point-radius")
    );
    let bad = dir.path().join("bad.json");
    std::fs::write(&bad, "{\"params\": {}}").expect("write");
    let err = cli_riskmap(&map_args(bad, dir.path().join("m.png"))).expect_err("bad json");
    assert!(err.to_string().contains("bad.json"), "{err}");
    assert!(
        !dir.path().join("m.png").exists(),
        "no picture from bad input"
    );
}
