//! The serde mirrors in `riskshare::msgs` must match `msgs/msg/*.msg` field for field:
//! CDR is positional, so a renamed, reordered or retyped field silently breaks interop
//! with rclcpp/rclpy, Cyclone DDS and rosbag2. This test parses the `.msg` files and
//! compares them with what the Rust structs actually serialize (through a serializer
//! that records each primitive's exact type and each array's length).

use riskshare::model::QpStatus;
use riskshare::msgs::{AgentSpecMsg, F64Array, RiskStateMsg, Time, Vector3};
use serde::ser::{self, Serialize};
use std::fmt;

// ------------------------------------------------------------------ recording serializer

#[derive(Debug)]
struct Unsupported(String);
impl fmt::Display for Unsupported {
    fn fmt(&self, f: &mut fmt::Formatter) -> fmt::Result {
        f.write_str(&self.0)
    }
}
impl std::error::Error for Unsupported {}
impl ser::Error for Unsupported {
    fn custom<T: fmt::Display>(msg: T) -> Self {
        Unsupported(msg.to_string())
    }
}

/// Records `path: type` lines. Fixed arrays (serde tuples) become `T[N]`, sequences
/// `T[]` (from their first element).
#[derive(Default)]
struct Rec {
    out: Vec<(String, String)>,
    path: Vec<String>,
    /// Inside a tuple/seq: (element type seen, count, is_fixed).
    array: Option<(Option<String>, usize, bool)>,
    /// Inside a struct that is an array element: its `type name` field lines.
    elem_fields: Option<Vec<String>>,
}

impl Rec {
    fn prim(&mut self, ty: &str) -> Result<(), Unsupported> {
        if let Some(fields) = self.elem_fields.as_mut() {
            let name = self.path.last().cloned().unwrap_or_default();
            fields.push(format!("{ty} {name}"));
            return Ok(());
        }
        if let Some((elem, count, _)) = self.array.as_mut() {
            match elem {
                Some(t) if t != ty => return Err(Unsupported(format!("mixed array {t} / {ty}"))),
                _ => *elem = Some(ty.to_string()),
            }
            *count += 1;
        } else {
            self.out.push((self.path.join("."), ty.to_string()));
        }
        Ok(())
    }
}

macro_rules! prim {
    ($f:ident, $t:ty, $name:expr) => {
        fn $f(self, _v: $t) -> Result<(), Unsupported> {
            self.prim($name)
        }
    };
}

impl ser::Serializer for &mut Rec {
    type Ok = ();
    type Error = Unsupported;
    type SerializeSeq = Self;
    type SerializeTuple = Self;
    type SerializeTupleStruct = ser::Impossible<(), Unsupported>;
    type SerializeTupleVariant = ser::Impossible<(), Unsupported>;
    type SerializeMap = ser::Impossible<(), Unsupported>;
    type SerializeStruct = Self;
    type SerializeStructVariant = ser::Impossible<(), Unsupported>;
    prim!(serialize_bool, bool, "bool");
    prim!(serialize_i8, i8, "int8");
    prim!(serialize_i16, i16, "int16");
    prim!(serialize_i32, i32, "int32");
    prim!(serialize_i64, i64, "int64");
    prim!(serialize_u8, u8, "uint8");
    prim!(serialize_u16, u16, "uint16");
    prim!(serialize_u32, u32, "uint32");
    prim!(serialize_u64, u64, "uint64");
    prim!(serialize_f32, f32, "float32");
    prim!(serialize_f64, f64, "float64");
    prim!(serialize_str, &str, "string");
    fn serialize_char(self, _v: char) -> Result<(), Unsupported> {
        Err(Unsupported("char".into()))
    }
    fn serialize_bytes(self, _v: &[u8]) -> Result<(), Unsupported> {
        Err(Unsupported("bytes".into()))
    }
    fn serialize_none(self) -> Result<(), Unsupported> {
        Err(Unsupported("Option".into()))
    }
    fn serialize_some<T: ?Sized + Serialize>(self, _v: &T) -> Result<(), Unsupported> {
        Err(Unsupported("Option".into()))
    }
    fn serialize_unit(self) -> Result<(), Unsupported> {
        Err(Unsupported("unit".into()))
    }
    fn serialize_unit_struct(self, _n: &'static str) -> Result<(), Unsupported> {
        Err(Unsupported("unit struct".into()))
    }
    fn serialize_unit_variant(
        self,
        _n: &'static str,
        _i: u32,
        _v: &'static str,
    ) -> Result<(), Unsupported> {
        Err(Unsupported("enum".into()))
    }
    fn serialize_newtype_struct<T: ?Sized + Serialize>(
        self,
        _n: &'static str,
        v: &T,
    ) -> Result<(), Unsupported> {
        v.serialize(self)
    }
    fn serialize_newtype_variant<T: ?Sized + Serialize>(
        self,
        _n: &'static str,
        _i: u32,
        _v: &'static str,
        _value: &T,
    ) -> Result<(), Unsupported> {
        Err(Unsupported("enum".into()))
    }
    fn serialize_seq(self, _len: Option<usize>) -> Result<Self, Unsupported> {
        self.begin_array(false)?;
        Ok(self)
    }
    fn serialize_tuple(self, _len: usize) -> Result<Self, Unsupported> {
        self.begin_array(true)?;
        Ok(self)
    }
    fn serialize_tuple_struct(
        self,
        _n: &'static str,
        _l: usize,
    ) -> Result<Self::SerializeTupleStruct, Unsupported> {
        Err(Unsupported("tuple struct".into()))
    }
    fn serialize_tuple_variant(
        self,
        _n: &'static str,
        _i: u32,
        _v: &'static str,
        _l: usize,
    ) -> Result<Self::SerializeTupleVariant, Unsupported> {
        Err(Unsupported("enum".into()))
    }
    fn serialize_map(self, _l: Option<usize>) -> Result<Self::SerializeMap, Unsupported> {
        Err(Unsupported("map".into()))
    }
    fn serialize_struct(self, _n: &'static str, _l: usize) -> Result<Self, Unsupported> {
        if self.array.is_some() {
            // An array of structs: its element type is written `{ty name; ...}`.
            if self.elem_fields.is_some() {
                return Err(Unsupported("struct inside an array's struct".into()));
            }
            self.elem_fields = Some(Vec::new());
        }
        Ok(self)
    }
    fn serialize_struct_variant(
        self,
        _n: &'static str,
        _i: u32,
        _v: &'static str,
        _l: usize,
    ) -> Result<Self::SerializeStructVariant, Unsupported> {
        Err(Unsupported("enum".into()))
    }
}

impl Rec {
    fn begin_array(&mut self, fixed: bool) -> Result<(), Unsupported> {
        if self.array.is_some() {
            return Err(Unsupported("nested arrays".into()));
        }
        self.array = Some((None, 0, fixed));
        Ok(())
    }
    fn end_array(&mut self) -> Result<(), Unsupported> {
        let Some((elem, count, fixed)) = self.array.take() else {
            return Err(Unsupported("unbalanced array".into()));
        };
        let elem = elem.ok_or_else(|| {
            Unsupported(format!(
                "{}: give the sample a non-empty array",
                self.path.join(".")
            ))
        })?;
        let ty = if fixed {
            format!("{elem}[{count}]")
        } else {
            format!("{elem}[]")
        };
        self.out.push((self.path.join("."), ty));
        Ok(())
    }
}

impl ser::SerializeSeq for &mut Rec {
    type Ok = ();
    type Error = Unsupported;
    fn serialize_element<T: ?Sized + Serialize>(&mut self, v: &T) -> Result<(), Unsupported> {
        v.serialize(&mut **self)
    }
    fn end(self) -> Result<(), Unsupported> {
        self.end_array()
    }
}

impl ser::SerializeTuple for &mut Rec {
    type Ok = ();
    type Error = Unsupported;
    fn serialize_element<T: ?Sized + Serialize>(&mut self, v: &T) -> Result<(), Unsupported> {
        v.serialize(&mut **self)
    }
    fn end(self) -> Result<(), Unsupported> {
        self.end_array()
    }
}

impl ser::SerializeStruct for &mut Rec {
    type Ok = ();
    type Error = Unsupported;
    fn serialize_field<T: ?Sized + Serialize>(
        &mut self,
        key: &'static str,
        v: &T,
    ) -> Result<(), Unsupported> {
        self.path.push(key.to_string());
        let r = v.serialize(&mut **self);
        self.path.pop();
        r
    }
    fn end(self) -> Result<(), Unsupported> {
        match self.elem_fields.take() {
            Some(fields) => self.prim(&format!("{{{}}}", fields.join("; "))),
            None => Ok(()),
        }
    }
}

fn layout<T: Serialize>(value: &T) -> Vec<(String, String)> {
    let mut rec = Rec::default();
    value
        .serialize(&mut rec)
        .expect("serializable with the recorder");
    rec.out
}

// ------------------------------------------------------------------ .msg parser

#[derive(Debug, Default)]
struct MsgDef {
    fields: Vec<(String, String)>,
    constants: Vec<(String, String, String)>,
}

fn parse_msg(text: &str) -> MsgDef {
    let mut def = MsgDef::default();
    for raw in text.lines() {
        let line = raw.split('#').next().unwrap_or("").trim();
        if line.is_empty() {
            continue;
        }
        let (ty, rest) = line.split_once(char::is_whitespace).expect("TYPE NAME");
        let rest = rest.trim();
        if let Some((name, value)) = rest.split_once('=') {
            def.constants.push((
                ty.to_string(),
                name.trim().to_string(),
                value.trim().to_string(),
            ));
        } else {
            let name = rest.split_whitespace().next().expect("field name");
            def.fields.push((ty.to_string(), name.to_string()));
        }
    }
    def
}

/// The standard types the riskshare messages use, expanded (rosidl's definitions).
fn standard(ty: &str) -> Option<Vec<(&'static str, &'static str)>> {
    Some(match ty {
        "std_msgs/Header" => vec![("builtin_interfaces/Time", "stamp"), ("string", "frame_id")],
        "builtin_interfaces/Time" => vec![("int32", "sec"), ("uint32", "nanosec")],
        "geometry_msgs/Vector3" => vec![("float64", "x"), ("float64", "y"), ("float64", "z")],
        _ => return None,
    })
}

fn flatten(fields: &[(String, String)], prefix: &str, out: &mut Vec<(String, String)>) {
    for (ty, name) in fields {
        let path = if prefix.is_empty() {
            name.clone()
        } else {
            format!("{prefix}.{name}")
        };
        if let Some(sub) = ty.strip_suffix("[]").and_then(standard) {
            let elem: Vec<String> = sub.iter().map(|(t, n)| format!("{t} {n}")).collect();
            out.push((path, format!("{{{}}}[]", elem.join("; "))));
            continue;
        }
        match standard(ty) {
            Some(sub) => {
                let sub: Vec<(String, String)> = sub
                    .iter()
                    .map(|(t, n)| (t.to_string(), n.to_string()))
                    .collect();
                flatten(&sub, &path, out);
            }
            None => out.push((path, ty.clone())),
        }
    }
}

fn msg_layout(file: &str) -> (Vec<(String, String)>, MsgDef) {
    let path = format!("{}/msgs/msg/{file}", env!("CARGO_MANIFEST_DIR"));
    let text = std::fs::read_to_string(&path).unwrap_or_else(|e| panic!("{path}: {e}"));
    let def = parse_msg(&text);
    let mut out = Vec::new();
    flatten(&def.fields, "", &mut out);
    (out, def)
}

// ------------------------------------------------------------------ the checks

#[test]
fn agent_spec_struct_matches_agent_spec_msg_field_for_field() {
    let (expected, _) = msg_layout("AgentSpec.msg");
    let actual = layout(&AgentSpecMsg::default());
    assert_eq!(actual, expected);
    // the fixed arrays really are fixed: 2 and 4 doubles
    assert!(expected.contains(&("noise_mean".into(), "float64[2]".into())));
    assert!(expected.contains(&("noise_cov".into(), "float64[4]".into())));
    assert!(expected.contains(&("dynamics".into(), "uint8".into())));
}

#[test]
fn agent_spec_dynamics_constants_match_the_msg() {
    let (_, def) = msg_layout("AgentSpec.msg");
    let mut constants = def.constants.clone();
    constants.sort();
    assert_eq!(
        constants,
        vec![
            (
                "uint8".to_string(),
                "DOUBLE_INTEGRATOR".to_string(),
                AgentSpecMsg::DOUBLE_INTEGRATOR.to_string()
            ),
            (
                "uint8".to_string(),
                "SINGLE_INTEGRATOR".to_string(),
                AgentSpecMsg::SINGLE_INTEGRATOR.to_string()
            ),
        ]
    );
}

#[test]
fn risk_state_struct_matches_risk_state_msg_field_for_field() {
    let (expected, _) = msg_layout("RiskState.msg");
    let sample = RiskStateMsg {
        neighbour_ids: vec!["agent_1".into()],
        neighbour_risks: vec![1.0],
        neighbour_shares: vec![0.5],
        neighbour_bounds: vec![1.0],
        neighbour_allowances: vec![0.5],
        nominal: Vector3::default(),
        observed_ids: vec!["agent_2".into()],
        observed_stamps: vec![Time::default()],
        observed_stale: vec![false],
        spec_ids: vec!["agent_0".into()],
        spec_stamps: vec![Time::default()],
        unobserved_ids: vec!["agent_3".into()],
        ..RiskStateMsg::default()
    };
    assert_eq!(layout(&sample), expected);
}

#[test]
fn risk_state_constants_match_the_msg_and_the_status_codes() {
    let (_, def) = msg_layout("RiskState.msg");
    let value = |name: &str| -> u8 {
        let (ty, _, v) = def
            .constants
            .iter()
            .find(|(_, n, _)| n == name)
            .unwrap_or_else(|| panic!("{name} not in RiskState.msg"));
        assert_eq!(ty, "uint8", "{name}");
        v.parse().expect("uint8 constant")
    };
    assert_eq!(def.constants.len(), 4);
    assert_eq!(value("STATUS_OPTIMAL"), RiskStateMsg::STATUS_OPTIMAL);
    assert_eq!(value("STATUS_RELAXED"), RiskStateMsg::STATUS_RELAXED);
    assert_eq!(value("STATUS_STALE"), RiskStateMsg::STATUS_STALE);
    assert_eq!(
        value("STATUS_RELAXED_ALL"),
        RiskStateMsg::STATUS_RELAXED_ALL
    );
    assert_eq!(QpStatus::Optimal.code(), RiskStateMsg::STATUS_OPTIMAL);
    assert_eq!(QpStatus::Relaxed.code(), RiskStateMsg::STATUS_RELAXED);
    assert_eq!(QpStatus::Stale.code(), RiskStateMsg::STATUS_STALE);
    assert_eq!(
        QpStatus::RelaxedAll.code(),
        RiskStateMsg::STATUS_RELAXED_ALL
    );
}

#[test]
fn the_recorder_tells_fixed_arrays_from_sequences_and_widths_apart() {
    // Guards the checks above against a recorder that would accept anything.
    #[derive(serde::Serialize)]
    struct S {
        a: u8,
        b: i32,
        c: F64Array<3>,
        d: Vec<String>,
    }
    let got = layout(&S {
        a: 0,
        b: 0,
        c: F64Array::default(),
        d: vec![String::new()],
    });
    let want: Vec<(String, String)> = [
        ("a", "uint8"),
        ("b", "int32"),
        ("c", "float64[3]"),
        ("d", "string[]"),
    ]
    .iter()
    .map(|(p, t)| (p.to_string(), t.to_string()))
    .collect();
    assert_eq!(got, want);
    let parsed = parse_msg("uint8 X=3 # c\nfloat64[3] c  # doc\nstring[] d\n");
    assert_eq!(
        parsed.constants,
        vec![("uint8".into(), "X".into(), "3".into())]
    );
    assert_eq!(
        parsed.fields,
        vec![
            ("float64[3]".into(), "c".into()),
            ("string[]".into(), "d".into())
        ]
    );
}
