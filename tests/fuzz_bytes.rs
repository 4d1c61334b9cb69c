//! A short, bounded fuzz run inside the normal test suite: random bytes and mutated
//! valid encodings through every CDR decoder and its input checks, and random or mutated
//! text through the scenario and snapshot parsers. Never a panic, and anything accepted
//! is valid (the properties are in `support/fuzz_checks.rs`, shared with `fuzz/`).

#[path = "support/fuzz_checks.rs"]
mod fuzz_checks;

use proptest::prelude::*;
use riskshare::bag::{cdr, convert};
use riskshare::msgs::Clock;
use serde_json::{Value, json};

const CASES: u32 = 1000;

fn config() -> ProptestConfig {
    ProptestConfig {
        cases: CASES,
        failure_persistence: None,
        ..ProptestConfig::default()
    }
}

// ---------------------------------------------------------------- CDR

/// Every decoder's check and one valid encoding of its message type.
fn decoders() -> Vec<(&'static str, fuzz_checks::Check, Vec<u8>)> {
    fuzz_checks::cdr_samples()
}

/// One edit of an encoded message.
#[derive(Clone, Debug)]
enum Mutation {
    /// Flip one bit of the byte at (index mod len).
    Flip(usize, u8),
    /// Keep only the first (n mod len) bytes.
    Truncate(usize),
    /// Append bytes.
    Extend(Vec<u8>),
    /// Overwrite 8 bytes at an 8-aligned body offset with a double (NaN, inf, huge...).
    Double(usize, f64),
    /// Overwrite 4 bytes at a 4-aligned body offset with a u32 (string and sequence
    /// lengths live in such slots).
    Word(usize, u32),
}

fn mutation() -> impl Strategy<Value = Mutation> {
    let double = prop_oneof![
        Just(f64::NAN),
        Just(f64::INFINITY),
        Just(f64::NEG_INFINITY),
        Just(1e300),
        Just(-1e7),
        Just(-0.0),
        Just(f64::MIN_POSITIVE),
        any::<f64>(),
    ];
    let word = prop_oneof![
        Just(0u32),
        Just(1),
        Just(0x7fff_ffff),
        Just(u32::MAX),
        Just(1 << 20),
        any::<u32>(),
    ];
    prop_oneof![
        3 => (any::<usize>(), 0..8u8).prop_map(|(i, b)| Mutation::Flip(i, b)),
        1 => any::<usize>().prop_map(Mutation::Truncate),
        1 => prop::collection::vec(any::<u8>(), 1..16).prop_map(Mutation::Extend),
        3 => (any::<usize>(), double).prop_map(|(i, v)| Mutation::Double(i, v)),
        2 => (any::<usize>(), word).prop_map(|(i, v)| Mutation::Word(i, v)),
    ]
}

fn apply(bytes: &mut Vec<u8>, m: &Mutation) {
    // Offsets count from the end of the 4-byte encapsulation header, as CDR alignment does.
    let slot = |i: usize, width: usize, len: usize| {
        let slots = len.saturating_sub(4) / width;
        (slots > 0).then(|| 4 + (i % slots) * width)
    };
    match m {
        Mutation::Flip(i, b) if !bytes.is_empty() => {
            let k = i % bytes.len();
            bytes[k] ^= 1 << b;
        }
        Mutation::Truncate(n) if !bytes.is_empty() => bytes.truncate(n % bytes.len()),
        Mutation::Extend(extra) => bytes.extend_from_slice(extra),
        Mutation::Double(i, v) => {
            if let Some(k) = slot(*i, 8, bytes.len()) {
                bytes[k..k + 8].copy_from_slice(&v.to_le_bytes());
            }
        }
        Mutation::Word(i, v) => {
            if let Some(k) = slot(*i, 4, bytes.len()) {
                bytes[k..k + 4].copy_from_slice(&v.to_le_bytes());
            }
        }
        _ => {}
    }
}

#[test]
fn every_decoder_accepts_its_own_valid_encoding() {
    // The mutation tests start from these: they must be valid to begin with, or the
    // mutations would explore nothing but the error path.
    let limits = riskshare::validate::Limits::default();
    for (name, check, bytes) in decoders() {
        check(&bytes);
        match name {
            "cdr_odometry" => {
                let m = cdr::decode(&bytes).expect("decodes");
                riskshare::validate::odometry_state(&m, &limits).expect("valid odometry");
            }
            "cdr_twist_stamped" => {
                let m = cdr::decode(&bytes).expect("decodes");
                riskshare::validate::command(&m, 1.0).expect("valid command");
            }
            "cdr_accel_stamped" => {
                let m = cdr::decode(&bytes).expect("decodes");
                let c =
                    riskshare::validate::accel_command(&m, &riskshare::qp::Bounds::symmetric(4.0))
                        .expect("valid acceleration");
                assert!(!c.clamped, "the sample lies inside the box");
            }
            "cdr_agent_spec" | "cdr_agent_spec:double_integrator" => {
                let m = cdr::decode(&bytes).expect("decodes");
                riskshare::validate::agent_spec(&m).expect("valid spec");
            }
            "cdr_risk_state" => {
                let m = cdr::decode(&bytes).expect("decodes");
                let names = ["agent_0", "agent_1", "a", ""];
                convert::decision_from_risk_state(&m, |n| names.iter().position(|x| *x == n))
                    .expect("valid risk state");
            }
            _ => {
                cdr::decode::<Clock>(&bytes).expect("decodes");
            }
        }
    }
}

proptest! {
    #![proptest_config(config())]

    #[test]
    fn random_bytes_never_panic_a_decoder(
        header in prop_oneof![Just(vec![0u8, 1, 0, 0]), Just(vec![0u8, 0, 0, 0]), Just(vec![])],
        body in prop::collection::vec(any::<u8>(), 0..400),
    ) {
        let mut bytes = header;
        bytes.extend(body);
        for (_, check, _) in decoders() {
            check(&bytes);
        }
    }

    #[test]
    fn mutated_valid_encodings_never_panic_and_what_decodes_is_checked(
        edits in prop::collection::vec(mutation(), 1..5),
    ) {
        for (_, check, valid) in decoders() {
            let mut bytes = valid;
            for e in &edits {
                apply(&mut bytes, e);
            }
            check(&bytes);
        }
    }
}

// ---------------------------------------------------------------- scenario TOML

const SWAP6: &str = include_str!("../scenarios/swap6.toml");
const RAMP: &str = include_str!("../scenarios/ramp_merge.toml");

/// Replacement tokens for a value: wrong types, out-of-range and non-finite numbers.
const TOKENS: &[&str] = &[
    "nan",
    "inf",
    "-inf",
    "-1",
    "0",
    "0.0",
    "1e308",
    "-1e308",
    "1e-320",
    "99999999999999999999",
    "\"x\"",
    "\"\"",
    "true",
    "[]",
    "[1.0]",
    "[1.0, 2.0]",
    "[[1.0, 2.0], [3.0, 4.0]]",
    "[3.0, 1.0]",
    "{}",
    "10000",
    "10001",
];

/// Lines that may be inserted: sections, keys that exist elsewhere, unknown keys.
const LINES: &[&str] = &[
    "[[agents]]",
    "name = \"x\"",
    "name = \"agent_0\"",
    "lane = \"nowhere\"",
    "lane = \"main\"",
    "goal = [1.0, 2.0]",
    "start = [0.0, 0.0]",
    "speed = [1.0, 0.5]",
    "merge_distance_m = 1e300",
    "bogus = 1",
    "[swap]",
    "agents = 3",
    "circle_radius = 1e300",
    "min_spacing = 1e300",
    "center = [1e308, 1e308]",
    "[lanes.x]",
    "points = [[0.0, 0.0], [0.0, 0.0]]",
    "points = [[1e308, 0.0], [-1e308, 0.0]]",
    "merge_s = 0.0",
    "[method]",
    "sensing_range = 0.0",
    "alpha = 0.9999999999999999",
    "[nominal]",
    "right_hand = \"sideways\"",
    "dt = 1e-300",
    "duration_s = 1e300",
];

#[derive(Clone, Debug)]
enum TextEdit {
    /// Delete line (k mod lines).
    DeleteLine(usize),
    /// Insert a line from LINES (or the given text) before line (k mod lines).
    InsertLine(usize, String),
    /// Replace the value after the `=` on line (k mod lines) with a token.
    ReplaceValue(usize, String),
    /// Keep the first (k mod chars) characters.
    Truncate(usize),
}

fn text_edit() -> impl Strategy<Value = TextEdit> {
    let line = prop_oneof![
        3 => prop::sample::select(LINES).prop_map(str::to_string),
        1 => "[a-z_\\[\\]=\" .0-9]{0,24}",
    ];
    let token = prop_oneof![
        4 => prop::sample::select(TOKENS).prop_map(str::to_string),
        1 => any::<f64>().prop_map(|v| format!("{v:?}")),
        1 => "\\PC{0,8}",
    ];
    prop_oneof![
        2 => any::<usize>().prop_map(TextEdit::DeleteLine),
        2 => (any::<usize>(), line).prop_map(|(k, l)| TextEdit::InsertLine(k, l)),
        4 => (any::<usize>(), token).prop_map(|(k, t)| TextEdit::ReplaceValue(k, t)),
        1 => any::<usize>().prop_map(TextEdit::Truncate),
    ]
}

fn edit_text(text: &str, edits: &[TextEdit]) -> String {
    let mut lines: Vec<String> = text.lines().map(str::to_string).collect();
    for e in edits {
        let n = lines.len().max(1);
        match e {
            TextEdit::DeleteLine(k) if !lines.is_empty() => {
                lines.remove(k % n);
            }
            TextEdit::InsertLine(k, l) => lines.insert(k % (lines.len() + 1), l.clone()),
            TextEdit::ReplaceValue(k, t) if !lines.is_empty() => {
                let line = &mut lines[k % n];
                if let Some(eq) = line.find('=') {
                    line.truncate(eq + 1);
                    line.push(' ');
                    line.push_str(t);
                }
            }
            TextEdit::Truncate(k) => {
                let joined = lines.join("\n");
                let cut: String = joined
                    .chars()
                    .take(k % (joined.chars().count() + 1))
                    .collect();
                lines = cut.lines().map(str::to_string).collect();
            }
            _ => {}
        }
    }
    lines.join("\n")
}

#[test]
fn the_shipped_scenarios_pass_the_scenario_check() {
    for text in [SWAP6, RAMP] {
        riskshare::scenario::Scenario::from_toml_str(text, "<test>").expect("valid scenario");
        fuzz_checks::scenario_toml(text);
    }
}

proptest! {
    #![proptest_config(config())]

    #[test]
    fn random_text_never_panics_the_scenario_parser(text in "\\PC{0,200}") {
        fuzz_checks::scenario_toml(&text);
    }

    #[test]
    fn mutated_scenarios_never_panic_and_what_is_accepted_runs(
        ramp in any::<bool>(),
        edits in prop::collection::vec(text_edit(), 1..4),
    ) {
        let text = edit_text(if ramp { RAMP } else { SWAP6 }, &edits);
        fuzz_checks::scenario_toml(&text);
    }
}

// ---------------------------------------------------------------- snapshot JSON

fn snapshot() -> Value {
    serde_json::from_str(fuzz_checks::SNAPSHOT).expect("the reference snapshot is JSON")
}

/// JSON values to put in place of any node: plausible numbers and pairs (so that many
/// edited snapshots stay valid), wrong types, huge and negative numbers.
fn json_value() -> impl Strategy<Value = Value> {
    prop_oneof![
        3 => (-3.0..3.0f64).prop_map(|v| json!(v)),
        2 => (-3.0..3.0f64, -3.0..3.0f64).prop_map(|(a, b)| json!([a, b])),
        2 => prop::sample::select(vec![
            json!(null),
            json!(-1.0),
            json!(0),
            json!(1e308),
            json!(-1e308),
            json!(1e300),
            json!(1e-320),
            json!("x"),
            json!(""),
            json!(true),
            json!([]),
            json!([1e308, -1e308]),
            json!([[1e308, 0], [0, 1e308]]),
            json!([[1, 2], [3, 4]]),
            json!({}),
            json!("equal"),
            json!(0.9999999999999999),
        ]),
        1 => any::<f64>()
            .prop_filter("JSON numbers are finite", |v| v.is_finite())
            .prop_map(|v| json!(v)),
    ]
}

/// Walks down a pseudo-random path (chosen by the digits of `choice`), usually to a
/// leaf, and replaces the node where it stops with `v`; with `remove`, may instead delete
/// a key on the way.
fn edit_json(doc: &mut Value, mut choice: usize, v: Value, remove: bool) {
    let mut node = doc;
    let mut depth = 0;
    loop {
        let len = match &*node {
            Value::Object(m) => m.len(),
            Value::Array(a) => a.len(),
            _ => 0,
        };
        if len == 0 {
            break;
        }
        // Mostly down to a leaf; below the top two levels, one time in eight replace a
        // whole container.
        if depth >= 2 && choice.is_multiple_of(8) {
            break;
        }
        choice /= 8;
        depth += 1;
        let k = choice % len;
        choice /= len;
        if remove
            && choice.is_multiple_of(2)
            && let Value::Object(m) = node
        {
            if let Some(key) = m.keys().nth(k).cloned() {
                m.remove(&key);
            }
            return;
        }
        node = match node {
            Value::Object(m) => match m.values_mut().nth(k) {
                Some(child) => child,
                None => return,
            },
            Value::Array(a) => &mut a[k],
            _ => return,
        };
    }
    *node = v;
}

#[test]
fn the_reference_snapshot_passes_the_snapshot_check() {
    let text = snapshot().to_string();
    riskshare::snapshot::Snapshot::from_json(&text)
        .expect("parses")
        .resolve()
        .expect("resolves");
    fuzz_checks::snapshot_json(&text);
}

proptest! {
    #![proptest_config(config())]

    #[test]
    fn random_text_never_panics_the_snapshot_parser(text in "\\PC{0,200}") {
        fuzz_checks::snapshot_json(&text);
    }

    #[test]
    fn mutated_snapshots_never_panic_and_what_is_accepted_gives_valid_commands(
        edits in prop::collection::vec((any::<usize>(), json_value(), prop::bool::weighted(0.2)), 1..4),
    ) {
        let mut doc = snapshot();
        for (choice, v, remove) in edits {
            edit_json(&mut doc, choice, v, remove);
        }
        fuzz_checks::snapshot_json(&doc.to_string());
    }
}

// ---------------------------------------------------------------- fuzz findings

/// cargo-fuzz `snapshot_json` found this: a radius of 1.7e200 is finite, so the snapshot
/// was accepted, but the margin squared overflowed and the agent's risk came out infinite
/// (and its shares NaN). Magnitudes beyond `validate::Limits` are now refused.
#[test]
fn snapshots_with_overflowing_magnitudes_are_refused_naming_the_field() {
    let cases: [(&str, Value, &str); 5] = [
        ("/params/radius", json!(1.7e200), "params.radius"),
        ("/agents/0/radius", json!(5e3), "agents[0].radius"),
        (
            "/agents/0/position",
            json!([1e200, 0.0]),
            "agents[0].position",
        ),
        (
            "/agents/2/velocity",
            json!([0.0, -1e5]),
            "agents[2].velocity",
        ),
        ("/params/c", json!(1e300), "params.c"),
    ];
    for (pointer, value, field) in cases {
        let mut doc = snapshot();
        *doc.pointer_mut(pointer).expect("pointer into the snapshot") = value;
        let snap = riskshare::snapshot::Snapshot::from_json(&doc.to_string()).expect("parses");
        let e = snap.resolve().expect_err(pointer);
        assert_eq!(e.field, field, "{e}");
        fuzz_checks::snapshot_json(&doc.to_string());
    }
}

/// Scenario values that TOML can carry and that were accepted before the scenario
/// applied `validate::Limits` (found while making the scenario check demand finite
/// risks): `nan` goals, radii whose square overflows, an offset `c` whose sum over the
/// pairs overflows, and a swap circle pushed to infinity.
#[test]
fn scenarios_with_overflowing_or_non_finite_values_are_refused_naming_the_field() {
    let cases = [
        ("goal = [1.0, 0.0]", "goal = [nan, 0.0]", "agents[0].goal"),
        ("goal = [1.0, 0.0]", "goal = [1e300, 0.0]", "agents[0].goal"),
        (
            "start = [0.0, 0.0]",
            "start = [0.0, 0.0]\nradius = 1e200",
            "agents[0].radius",
        ),
        (
            "start = [0.0, 0.0]",
            "start = [0.0, 0.0]\nstart_velocity = [inf, 0.0]",
            "agents[0].start_velocity",
        ),
        (
            "goal = [1.0, 0.0]",
            "goal = [1.0, 0.0]\n[method]\nc = 1e300",
            "method.c",
        ),
    ];
    let good = "name = \"t\"\ndt = 0.1\nduration_s = 1.0\n\n[[agents]]\nname = \"a\"\nstart = [0.0, 0.0]\ngoal = [1.0, 0.0]\n";
    riskshare::scenario::Scenario::from_toml_str(good, "<good>").expect("the base is valid");
    for (from, to, field) in cases {
        let text = good.replacen(from, to, 1);
        let e = riskshare::scenario::Scenario::from_toml_str(&text, "<t>").expect_err(to);
        assert_eq!(e.field, field, "{e}");
    }
    let swap = "name = \"s\"\ndt = 0.1\nduration_s = 1.0\n[swap]\nagents = 4\ncircle_radius = 5.0\ncenter = [1e308, 0.0]\n";
    let e = riskshare::scenario::Scenario::from_toml_str(swap, "<t>").expect_err("swap");
    assert_eq!(e.field, "swap", "{e}");
}

/// Guards the mutation tests against being vacuous: mutated scenarios and snapshots must
/// be accepted often enough for "what is accepted is valid" to be exercised, and refused
/// often enough for the error paths to be.
#[test]
fn mutations_give_both_accepted_and_refused_documents() {
    use proptest::strategy::ValueTree;
    use proptest::test_runner::TestRunner;
    let mut runner = TestRunner::deterministic();
    let scenario_edits = (any::<bool>(), prop::collection::vec(text_edit(), 1..4));
    let snapshot_edits = prop::collection::vec(
        (any::<usize>(), json_value(), prop::bool::weighted(0.2)),
        1..4,
    );
    let (mut scn_ok, mut snap_ok) = (0, 0);
    for _ in 0..500 {
        let (ramp, edits) = scenario_edits
            .new_tree(&mut runner)
            .expect("tree")
            .current();
        let text = edit_text(if ramp { RAMP } else { SWAP6 }, &edits);
        scn_ok += usize::from(riskshare::scenario::Scenario::from_toml_str(&text, "<t>").is_ok());
        let mut doc = snapshot();
        for (choice, v, remove) in snapshot_edits
            .new_tree(&mut runner)
            .expect("tree")
            .current()
        {
            edit_json(&mut doc, choice, v, remove);
        }
        snap_ok += usize::from(
            riskshare::snapshot::Snapshot::from_json(&doc.to_string())
                .is_ok_and(|s| s.resolve().is_ok()),
        );
    }
    assert!(
        (50..=475).contains(&scn_ok),
        "scenarios accepted {scn_ok}/500"
    );
    // Most edits break a snapshot's types; about 8% stay valid, which over the 1000
    // cases of the mutation test is some 80 accepted snapshots stepped and checked.
    assert!(
        (25..=475).contains(&snap_ok),
        "snapshots accepted {snap_ok}/500"
    );
}
