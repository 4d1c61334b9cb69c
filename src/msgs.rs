//! Serde mirrors of the ROS 2 messages riskshare speaks.
//!
//! The field order and types follow the canonical `.msg` definitions exactly, because
//! CDR (the DDS wire format and the format of rosbag2's MCAP files) is positional: a
//! struct here serializes to the same bytes as the message does from rclcpp or rclpy.
//! Fixed-size arrays (`float64[36]`, `float64[4]`, ...) are CDR sequences without a
//! length prefix, i.e. serde tuples; variable arrays are serde sequences.
//!
//! Standard types: `builtin_interfaces/Time`, `std_msgs/Header`, `geometry_msgs/{Point,
//! Quaternion, Pose, PoseWithCovariance, Vector3, Twist, TwistWithCovariance,
//! TwistStamped, Accel, AccelStamped}`, `nav_msgs/Odometry`, `rosgraph_msgs/Clock`,
//! `visualization_msgs/{Marker, MarkerArray}` (with `std_msgs/ColorRGBA`,
//! `builtin_interfaces/Duration` and the unused texture and mesh fields' types).
//! riskshare's own types are `riskshare_msgs/{AgentSpec, RiskState}`, defined in
//! `msgs/msg/*.msg`.

use serde::de::{Deserializer, Error as _, SeqAccess, Visitor};
use serde::ser::{SerializeTuple, Serializer};
use serde::{Deserialize, Serialize};
use std::fmt;

/// A fixed-size `float64[N]` array (CDR: N doubles, no length prefix).
///
/// serde derives tuples only up to 32 elements; covariance matrices have 36, so this
/// newtype serializes any length as a tuple.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct F64Array<const N: usize>(pub [f64; N]);

impl<const N: usize> Default for F64Array<N> {
    fn default() -> Self {
        Self([0.0; N])
    }
}

impl<const N: usize> Serialize for F64Array<N> {
    fn serialize<S: Serializer>(&self, serializer: S) -> Result<S::Ok, S::Error> {
        let mut tuple = serializer.serialize_tuple(N)?;
        for value in &self.0 {
            tuple.serialize_element(value)?;
        }
        tuple.end()
    }
}

impl<'de, const N: usize> Deserialize<'de> for F64Array<N> {
    fn deserialize<D: Deserializer<'de>>(deserializer: D) -> Result<Self, D::Error> {
        struct ArrayVisitor<const M: usize>;
        impl<'de, const M: usize> Visitor<'de> for ArrayVisitor<M> {
            type Value = F64Array<M>;
            fn expecting(&self, f: &mut fmt::Formatter) -> fmt::Result {
                write!(f, "an array of {M} float64 values")
            }
            fn visit_seq<A: SeqAccess<'de>>(self, mut seq: A) -> Result<Self::Value, A::Error> {
                let mut out = [0.0; M];
                for (k, slot) in out.iter_mut().enumerate() {
                    *slot = seq
                        .next_element()?
                        .ok_or_else(|| A::Error::invalid_length(k, &self))?;
                }
                Ok(F64Array(out))
            }
        }
        deserializer.deserialize_tuple(N, ArrayVisitor::<N>)
    }
}

/// `builtin_interfaces/msg/Time`.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct Time {
    /// Whole seconds.
    pub sec: i32,
    /// Nanoseconds within the second, in `0..1_000_000_000`.
    pub nanosec: u32,
}

impl Time {
    /// The time `nanos` nanoseconds after the epoch (sim time starts at 0).
    pub fn from_nanos(nanos: u64) -> Self {
        Self {
            sec: (nanos / 1_000_000_000) as i32,
            nanosec: (nanos % 1_000_000_000) as u32,
        }
    }

    /// Nanoseconds since the epoch; negative seconds saturate at 0.
    pub fn to_nanos(self) -> u64 {
        if self.sec < 0 {
            return 0;
        }
        self.sec as u64 * 1_000_000_000 + u64::from(self.nanosec)
    }
}

/// `std_msgs/msg/Header`.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Header {
    /// Time of the data.
    pub stamp: Time,
    /// Coordinate frame of the data.
    pub frame_id: String,
}

/// `geometry_msgs/msg/Point`.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Point {
    /// x (m).
    pub x: f64,
    /// y (m).
    pub y: f64,
    /// z (m).
    pub z: f64,
}

/// `geometry_msgs/msg/Quaternion`.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Quaternion {
    /// x component.
    pub x: f64,
    /// y component.
    pub y: f64,
    /// z component.
    pub z: f64,
    /// w component.
    pub w: f64,
}

impl Default for Quaternion {
    /// The identity rotation (the ROS 2 default is `w = 1`).
    fn default() -> Self {
        Self {
            x: 0.0,
            y: 0.0,
            z: 0.0,
            w: 1.0,
        }
    }
}

impl Quaternion {
    /// A rotation by `yaw` radians about z.
    pub fn from_yaw(yaw: f64) -> Self {
        Self {
            x: 0.0,
            y: 0.0,
            z: (yaw / 2.0).sin(),
            w: (yaw / 2.0).cos(),
        }
    }
}

/// `geometry_msgs/msg/Pose`.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Pose {
    /// Position (m).
    pub position: Point,
    /// Orientation.
    pub orientation: Quaternion,
}

/// `geometry_msgs/msg/PoseWithCovariance`.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct PoseWithCovariance {
    /// The pose.
    pub pose: Pose,
    /// Row-major 6x6 covariance over (x, y, z, rot x, rot y, rot z).
    pub covariance: F64Array<36>,
}

/// `geometry_msgs/msg/Vector3`.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Vector3 {
    /// x.
    pub x: f64,
    /// y.
    pub y: f64,
    /// z.
    pub z: f64,
}

/// `geometry_msgs/msg/Twist`.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Twist {
    /// Linear velocity (m/s).
    pub linear: Vector3,
    /// Angular velocity (rad/s).
    pub angular: Vector3,
}

/// `geometry_msgs/msg/TwistWithCovariance`.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct TwistWithCovariance {
    /// The twist.
    pub twist: Twist,
    /// Row-major 6x6 covariance.
    pub covariance: F64Array<36>,
}

/// `geometry_msgs/msg/TwistStamped`: the velocity command an agent sends the simulator.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct TwistStamped {
    /// `stamp` is the stamp of the observation the command answers.
    pub header: Header,
    /// The commanded velocity (m/s) in `linear.x`, `linear.y`.
    pub twist: Twist,
}

/// `geometry_msgs/msg/Accel`.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Accel {
    /// Linear acceleration (m/s^2).
    pub linear: Vector3,
    /// Angular acceleration (rad/s^2).
    pub angular: Vector3,
}

/// `geometry_msgs/msg/AccelStamped`: the acceleration command a double-integrator agent
/// sends the simulator (`/<agent>/cmd_accel`).
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct AccelStamped {
    /// `stamp` is the stamp of the observation the command answers.
    pub header: Header,
    /// The commanded acceleration (m/s^2) in `linear.x`, `linear.y`.
    pub accel: Accel,
}

/// `nav_msgs/msg/Odometry`: one agent's state, as the simulator publishes it.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Odometry {
    /// Stamp (sim time) and frame (`world`).
    pub header: Header,
    /// The agent's name.
    pub child_frame_id: String,
    /// Position in `world`.
    pub pose: PoseWithCovariance,
    /// Realized velocity over the last step (m/s), in `world` axes.
    pub twist: TwistWithCovariance,
}

/// `rosgraph_msgs/msg/Clock`.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct Clock {
    /// Current sim time.
    pub clock: Time,
}

/// `riskshare_msgs/msg/AgentSpec` (see `msgs/msg/AgentSpec.msg`).
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct AgentSpecMsg {
    /// Stamp of publication.
    pub header: Header,
    /// Agent name.
    pub name: String,
    /// Safety radius (m).
    pub radius: f64,
    /// CBF gain (1/s).
    pub gamma: f64,
    /// Velocity bound per axis (m/s).
    pub u_max: f64,
    /// Noise mean (m/s).
    pub noise_mean: F64Array<2>,
    /// Noise covariance, row-major 2x2.
    pub noise_cov: F64Array<4>,
    /// [`AgentSpecMsg::SINGLE_INTEGRATOR`] or [`AgentSpecMsg::DOUBLE_INTEGRATOR`].
    pub dynamics: u8,
    /// Double integrators: acceleration bound per axis (m/s^2); 0 otherwise.
    pub a_max: f64,
    /// Double integrators: second-order CBF gain (1/s); 0 otherwise.
    pub gamma2: f64,
    /// Double integrators: control period (s); 0 otherwise.
    pub dt: f64,
}

impl AgentSpecMsg {
    /// `x' = u + eps`: the command is a velocity (`cmd_vel`).
    pub const SINGLE_INTEGRATOR: u8 = 0;
    /// `x' = v + eps`, `v' = u`: the command is an acceleration (`cmd_accel`).
    pub const DOUBLE_INTEGRATOR: u8 = 1;
}

/// `riskshare_msgs/msg/RiskState` (see `msgs/msg/RiskState.msg`).
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct RiskStateMsg {
    /// `stamp` is the stamp of the observation answered.
    pub header: Header,
    /// Agent name.
    pub name: String,
    /// Aggregated risk R_i.
    pub risk: f64,
    /// Observed neighbours.
    pub neighbour_ids: Vec<String>,
    /// R_j for each neighbour.
    pub neighbour_risks: Vec<f64>,
    /// w_ij for each neighbour.
    pub neighbour_shares: Vec<f64>,
    /// b_ij for each neighbour (m^2/s).
    pub neighbour_bounds: Vec<f64>,
    /// The right-hand side of this agent's row towards each neighbour (m^2/s).
    pub neighbour_allowances: Vec<f64>,
    /// Nominal velocity.
    pub nominal: Vector3,
    /// Chosen command.
    pub command: Vector3,
    /// One of the `STATUS_*` constants.
    pub status: u8,
    /// Decision wall time (us).
    pub solve_time_us: f64,
    /// Share rule (`gated`, `paper`, `equal`).
    pub allocation: String,
    /// Share gate l0 (m^2/s).
    pub share_gate: f64,
    /// Split (`relclip`, `world`, `relative`).
    pub split: String,
    /// Relaxation (`staged`, `uniform`).
    pub relaxation: String,
    /// CVaR confidence level.
    pub alpha: f64,
    /// Loss offset.
    pub c: f64,
    /// Sensing range (m); 0 = full observation.
    pub sensing_range: f64,
    /// Agents observed from a sample of another stamp than `header.stamp`.
    pub observed_ids: Vec<String>,
    /// The stamp of each of those samples (same order).
    pub observed_stamps: Vec<Time>,
    /// Whether each of those was taken as stale (same order).
    pub observed_stale: Vec<bool>,
    /// Agents whose specification used is a published one that differs from the
    /// scenario's.
    pub spec_ids: Vec<String>,
    /// The header stamp of each of those published specifications (same order).
    pub spec_stamps: Vec<Time>,
    /// Scenario agents this decision did not observe at all.
    pub unobserved_ids: Vec<String>,
}

impl RiskStateMsg {
    /// The QP was solved exactly.
    pub const STATUS_OPTIMAL: u8 = 0;
    /// The QP was infeasible; the relaxation was solved.
    pub const STATUS_RELAXED: u8 = 1;
    /// The agent's own observation was stale; it commands zero.
    pub const STATUS_STALE: u8 = 2;
    /// The QP was infeasible; every row was softened.
    pub const STATUS_RELAXED_ALL: u8 = 3;
}

/// `rcl_interfaces/msg/ParameterValue`.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct ParameterValue {
    /// One of `rcl_interfaces/msg/ParameterType`'s constants (1 bool, 2 integer, 3
    /// double, 4 string, ...).
    pub r#type: u8,
    /// Boolean value.
    pub bool_value: bool,
    /// Integer value.
    pub integer_value: i64,
    /// Double value.
    pub double_value: f64,
    /// String value.
    pub string_value: String,
    /// Byte array value.
    pub byte_array_value: Vec<u8>,
    /// Boolean array value.
    pub bool_array_value: Vec<bool>,
    /// Integer array value.
    pub integer_array_value: Vec<i64>,
    /// Double array value.
    pub double_array_value: Vec<f64>,
    /// String array value.
    pub string_array_value: Vec<String>,
}

impl ParameterValue {
    /// `ParameterType.PARAMETER_DOUBLE`.
    pub const DOUBLE: u8 = 3;
    /// `ParameterType.PARAMETER_STRING`.
    pub const STRING: u8 = 4;

    /// A double parameter value.
    pub fn double(v: f64) -> Self {
        Self {
            r#type: Self::DOUBLE,
            double_value: v,
            ..Self::default()
        }
    }

    /// A string parameter value.
    pub fn string(v: &str) -> Self {
        Self {
            r#type: Self::STRING,
            string_value: v.to_string(),
            ..Self::default()
        }
    }
}

/// `rcl_interfaces/msg/Parameter`.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Parameter {
    /// Parameter name.
    pub name: String,
    /// Its value.
    pub value: ParameterValue,
}

/// `rcl_interfaces/msg/ParameterEvent` (`/parameter_events`).
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct ParameterEvent {
    /// When the event occurred.
    pub stamp: Time,
    /// Fully qualified name of the node.
    pub node: String,
    /// Parameters declared (riskshare: every parameter with its value at start).
    pub new_parameters: Vec<Parameter>,
    /// Parameters changed.
    pub changed_parameters: Vec<Parameter>,
    /// Parameters deleted.
    pub deleted_parameters: Vec<Parameter>,
}

/// `diagnostic_msgs/msg/KeyValue`.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct KeyValue {
    /// Key.
    pub key: String,
    /// Value.
    pub value: String,
}

/// `diagnostic_msgs/msg/DiagnosticStatus`.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct DiagnosticStatus {
    /// `OK`, `WARN`, `ERROR` or `STALE`.
    pub level: u8,
    /// What is described.
    pub name: String,
    /// A human-readable summary.
    pub message: String,
    /// Hardware identifier (empty).
    pub hardware_id: String,
    /// Key-value pairs.
    pub values: Vec<KeyValue>,
}

impl DiagnosticStatus {
    /// Level `OK`.
    pub const OK: u8 = 0;
    /// Level `WARN`.
    pub const WARN: u8 = 1;
    /// Level `ERROR`.
    pub const ERROR: u8 = 2;
    /// Level `STALE`.
    pub const STALE: u8 = 3;

    /// The value of `key`, if present.
    pub fn value(&self, key: &str) -> Option<&str> {
        self.values
            .iter()
            .find(|kv| kv.key == key)
            .map(|kv| kv.value.as_str())
    }
}

/// `diagnostic_msgs/msg/DiagnosticArray` (`/diagnostics`).
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct DiagnosticArray {
    /// Stamp of the step described.
    pub header: Header,
    /// One status per agent.
    pub status: Vec<DiagnosticStatus>,
}

/// `builtin_interfaces/msg/Duration`.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct Duration {
    /// Whole seconds.
    pub sec: i32,
    /// Nanoseconds within the second, in `0..1_000_000_000`.
    pub nanosec: u32,
}

/// `std_msgs/msg/ColorRGBA`: a colour with components in [0, 1].
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct ColorRGBA {
    /// Red.
    pub r: f32,
    /// Green.
    pub g: f32,
    /// Blue.
    pub b: f32,
    /// Opacity (1 = opaque).
    pub a: f32,
}

/// `sensor_msgs/msg/CompressedImage` (a marker's texture; riskshare leaves it empty).
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct CompressedImage {
    /// Stamp and frame of the image.
    pub header: Header,
    /// `jpeg`, `png`, ...
    pub format: String,
    /// The compressed image.
    pub data: Vec<u8>,
}

/// `visualization_msgs/msg/UVCoordinate` (a texture coordinate).
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct UVCoordinate {
    /// u in [0, 1].
    pub u: f32,
    /// v in [0, 1].
    pub v: f32,
}

/// `visualization_msgs/msg/MeshFile` (a mesh sent in the message; riskshare leaves it
/// empty).
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct MeshFile {
    /// File name (for its extension).
    pub filename: String,
    /// The file's bytes.
    pub data: Vec<u8>,
}

/// `visualization_msgs/msg/Marker` (ROS 2 Jazzy and Kilted: the same fields; Kilted adds
/// the constant `ARROW_STRIP`).
///
/// `repr(C)` keeps the fields a step of [`crate::markers`] rewrites (header, action,
/// pose, scale, colour, points) in the first 208 of the 448 bytes, in declaration order,
/// instead of spread over all of them (`markers_floor/100`: 2.0 us instead of 2.6 us
/// on this machine); the wire order is the declaration order either way.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[repr(C)]
pub struct Marker {
    /// Stamp and frame of the pose.
    pub header: Header,
    /// Namespace: with `id`, the marker's identity.
    pub ns: String,
    /// Identity within the namespace.
    pub id: i32,
    /// One of the type constants ([`Marker::ARROW`], ...).
    pub r#type: i32,
    /// [`Marker::ADD`], [`Marker::DELETE`] or [`Marker::DELETEALL`].
    pub action: i32,
    /// Pose in `header.frame_id`; `points` are relative to it.
    pub pose: Pose,
    /// Size (its meaning depends on the type).
    pub scale: Vector3,
    /// Colour.
    pub color: ColorRGBA,
    /// How long the marker lasts (0: until replaced or deleted).
    pub lifetime: Duration,
    /// Whether the marker is re-transformed into its frame every frame.
    pub frame_locked: bool,
    /// Points of line, list and arrow-with-points types.
    pub points: Vec<Point>,
    /// Per-point colours (empty, or one per point).
    pub colors: Vec<ColorRGBA>,
    /// Texture URI (unused).
    pub texture_resource: String,
    /// Embedded texture (unused).
    pub texture: CompressedImage,
    /// Texture coordinates (unused).
    pub uv_coordinates: Vec<UVCoordinate>,
    /// Text of a `TEXT_VIEW_FACING` marker.
    pub text: String,
    /// Mesh URI (unused).
    pub mesh_resource: String,
    /// Embedded mesh (unused).
    pub mesh_file: MeshFile,
    /// Whether a mesh uses its own materials (unused).
    pub mesh_use_embedded_materials: bool,
}

impl Marker {
    /// An arrow (from `points[0]` to `points[1]` when two points are given).
    pub const ARROW: i32 = 0;
    /// A cube.
    pub const CUBE: i32 = 1;
    /// A sphere.
    pub const SPHERE: i32 = 2;
    /// A cylinder along z (`scale.x`, `scale.y`: diameters; `scale.z`: height).
    pub const CYLINDER: i32 = 3;
    /// A polyline through `points`.
    pub const LINE_STRIP: i32 = 4;
    /// A segment per pair of `points`.
    pub const LINE_LIST: i32 = 5;
    /// Text facing the viewer (`scale.z`: its height).
    pub const TEXT_VIEW_FACING: i32 = 9;
    /// Add or replace the marker `(ns, id)`.
    pub const ADD: i32 = 0;
    /// Delete the marker `(ns, id)`.
    pub const DELETE: i32 = 2;
    /// Delete every marker (of `ns` if it is given).
    pub const DELETEALL: i32 = 3;
}

/// `visualization_msgs/msg/MarkerArray` (`/riskshare/markers`).
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct MarkerArray {
    /// The markers, applied in order.
    pub markers: Vec<Marker>,
}
