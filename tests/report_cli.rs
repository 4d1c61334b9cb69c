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

/// Standard base64 decoding, written here apart from the page's encoder.
fn unbase64(s: &str) -> Vec<u8> {
    let val = |c: u8| match c {
        b'A'..=b'Z' => c - b'A',
        b'a'..=b'z' => c - b'a' + 26,
        b'0'..=b'9' => c - b'0' + 52,
        b'+' => 62,
        b'/' => 63,
        _ => panic!("not base64: {c}"),
    };
    let mut out = Vec::new();
    for q in s.as_bytes().chunks(4) {
        let pad = q.iter().filter(|&&c| c == b'=').count();
        let n = q
            .iter()
            .map(|&c| if c == b'=' { 0 } else { u32::from(val(c)) })
            .fold(0u32, |n, v| (n << 6) | v);
        out.extend_from_slice(&n.to_be_bytes()[1..4 - pad]);
    }
    out
}

#[test]
fn report_writes_one_offline_replay_per_bag_holding_its_odometry() {
    let dir = tempfile::tempdir().expect("tmp");
    let scn = Scenario::from_file(&Path::new(MANIFEST).join("scenarios/swap6.toml"))
        .expect("swap6")
        .with_agents(4)
        .expect("4");
    // Two bags of one name in two directories: the second page is NAME_1.html.
    let mut bags = Vec::new();
    for sub in ["a", "b"] {
        std::fs::create_dir_all(dir.path().join(sub)).expect("dir");
        let bag = dir.path().join(sub).join("swap.mcap");
        record_trial(&bag, &scn, ControllerKind::Risk, 3, BagOptions::default()).expect("run");
        bags.push(bag);
    }
    let out = dir.path().join("report");
    cli_report(&ReportArgs {
        bags: bags.clone(),
        out: out.clone(),
    })
    .expect("report");
    let md = std::fs::read_to_string(out.join("report.md")).expect("md");
    let trace = riskshare::bag::read_trace(&bags[0]).expect("trace");
    for page in ["swap.html", "swap_1.html"] {
        assert!(md.contains(&format!("({page})")), "report.md links {page}");
        let html = std::fs::read_to_string(out.join(page)).expect(page);
        assert!(html.starts_with("<!DOCTYPE html>"), "{page}");
        for remote in ["http://", "https://", " src=", "<link", "@import", "url("] {
            assert!(
                !html.contains(remote),
                "{page} refers to something outside: {remote}"
            );
        }
        let start = html.find("id=\"riskshare-data\">").expect("data element") + 20;
        let end = start + html[start..].find("</script>").expect("end of data");
        let data: serde_json::Value = serde_json::from_str(&html[start..end]).expect("JSON");
        assert_eq!(data["names"], serde_json::json!(trace.names));
        let stamps: Vec<u64> = trace.steps.iter().map(|s| s.stamp_nanos).collect();
        assert_eq!(data["stamps_ns"], serde_json::json!(stamps));
        let pos = unbase64(data["pos"].as_str().expect("pos"));
        assert_eq!(pos.len(), trace.steps.len() * 4 * 2 * 4);
        for (k, s) in trace.steps.iter().enumerate() {
            for (a, st) in s.states.iter().enumerate() {
                let at = |c: usize| {
                    let o = ((k * 4 + a) * 2 + c) * 4;
                    f32::from_le_bytes(pos[o..o + 4].try_into().expect("4 bytes"))
                };
                assert_eq!(
                    (at(0), at(1)),
                    (st.position.x as f32, st.position.y as f32),
                    "step {k}, agent {a}"
                );
            }
        }
    }
}
