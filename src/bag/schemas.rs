//! ROS 2 message definitions in rosbag2's `ros2msg` schema format.
//!
//! An MCAP schema of encoding `ros2msg` holds the type's own `.msg` text followed, for
//! every type it depends on (directly or not), by a separator line of 80 `=`, a line
//! `MSG: pkg/Type` and that type's `.msg` text. Readers (`ros2 bag`, Foxglove,
//! `mcap-ros2-support`, `rosbags`) parse the fields from this text and decode the CDR
//! bytes by it, so the field lists must match the canonical definitions exactly. Comments
//! of the standard types are left out (they carry no meaning for decoding); the field
//! lines, including the constants and default values, are the canonical ones from
//! `ros2/common_interfaces` and `ros2/rcl_interfaces`. riskshare's own types are read
//! from `msgs/msg/*.msg` at compile time, so the bag always carries the package's text.

/// The separator rosbag2 writes between two definitions (80 `=`).
pub const SEPARATOR: &str =
    "================================================================================";

const TIME: &str = "int32 sec\nuint32 nanosec\n";
const HEADER: &str = "builtin_interfaces/Time stamp\nstring frame_id\n";
const POINT: &str = "float64 x\nfloat64 y\nfloat64 z\n";
const QUATERNION: &str = "float64 x 0\nfloat64 y 0\nfloat64 z 0\nfloat64 w 1\n";
const POSE: &str = "Point position\nQuaternion orientation\n";
const POSE_WITH_COVARIANCE: &str = "Pose pose\nfloat64[36] covariance\n";
const VECTOR3: &str = "float64 x\nfloat64 y\nfloat64 z\n";
const TWIST: &str = "Vector3  linear\nVector3  angular\n";
const TWIST_WITH_COVARIANCE: &str = "Twist twist\nfloat64[36] covariance\n";
const TWIST_STAMPED: &str = "std_msgs/Header header\nTwist twist\n";
const ACCEL: &str = "Vector3  linear\nVector3  angular\n";
const ACCEL_STAMPED: &str = "std_msgs/Header header\nAccel accel\n";
const ODOMETRY: &str = "std_msgs/Header header\nstring child_frame_id\n\
geometry_msgs/PoseWithCovariance pose\ngeometry_msgs/TwistWithCovariance twist\n";
const CLOCK: &str = "builtin_interfaces/Time clock\n";
const PARAMETER_EVENT: &str = "builtin_interfaces/Time stamp\nstring node\n\
Parameter[] new_parameters\nParameter[] changed_parameters\nParameter[] deleted_parameters\n";
const PARAMETER: &str = "string name\nParameterValue value\n";
const PARAMETER_VALUE: &str = "uint8 type\nbool bool_value\nint64 integer_value\n\
float64 double_value\nstring string_value\nbyte[] byte_array_value\nbool[] bool_array_value\n\
int64[] integer_array_value\nfloat64[] double_array_value\nstring[] string_array_value\n";
const DIAGNOSTIC_ARRAY: &str = "std_msgs/Header header\nDiagnosticStatus[] status\n";
const DIAGNOSTIC_STATUS: &str = "byte OK=0\nbyte WARN=1\nbyte ERROR=2\nbyte STALE=3\n\
byte level\nstring name\nstring message\nstring hardware_id\nKeyValue[] values\n";
const KEY_VALUE: &str = "string key\nstring value\n";
const DURATION: &str = "int32 sec\nuint32 nanosec\n";
const COLOR_RGBA: &str = "float32 r\nfloat32 g\nfloat32 b\nfloat32 a\n";
const COMPRESSED_IMAGE: &str = "std_msgs/Header header\nstring format\nuint8[] data\n";
const UV_COORDINATE: &str = "float32 u\nfloat32 v\n";
const MESH_FILE: &str = "string filename\nuint8[] data\n";
const MARKER_ARRAY: &str = "Marker[] markers\n";
// visualization_msgs/Marker as in ROS 2 Jazzy (Kilted adds the constant ARROW_STRIP=12;
// the fields, and so the bytes, are the same).
const MARKER: &str = "int32 ARROW=0\nint32 CUBE=1\nint32 SPHERE=2\nint32 CYLINDER=3\n\
int32 LINE_STRIP=4\nint32 LINE_LIST=5\nint32 CUBE_LIST=6\nint32 SPHERE_LIST=7\nint32 POINTS=8\n\
int32 TEXT_VIEW_FACING=9\nint32 MESH_RESOURCE=10\nint32 TRIANGLE_LIST=11\n\
int32 ADD=0\nint32 MODIFY=0\nint32 DELETE=2\nint32 DELETEALL=3\n\
std_msgs/Header header\nstring ns\nint32 id\nint32 type\nint32 action\n\
geometry_msgs/Pose pose\ngeometry_msgs/Vector3 scale\nstd_msgs/ColorRGBA color\n\
builtin_interfaces/Duration lifetime\nbool frame_locked\ngeometry_msgs/Point[] points\n\
std_msgs/ColorRGBA[] colors\nstring texture_resource\nsensor_msgs/CompressedImage texture\n\
UVCoordinate[] uv_coordinates\nstring text\nstring mesh_resource\nMeshFile mesh_file\n\
bool mesh_use_embedded_materials\n";
const AGENT_SPEC: &str = include_str!("../../msgs/msg/AgentSpec.msg");
const RISK_STATE: &str = include_str!("../../msgs/msg/RiskState.msg");

/// One message type riskshare records.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum MsgType {
    /// `nav_msgs/msg/Odometry` (`/<agent>/odom`).
    Odometry,
    /// `geometry_msgs/msg/TwistStamped` (`/<agent>/cmd_vel`).
    TwistStamped,
    /// `geometry_msgs/msg/AccelStamped` (`/<agent>/cmd_accel`, double integrators).
    AccelStamped,
    /// `rosgraph_msgs/msg/Clock` (`/clock`).
    Clock,
    /// `riskshare_msgs/msg/AgentSpec` (`/<agent>/spec`).
    AgentSpec,
    /// `riskshare_msgs/msg/RiskState` (`/<agent>/risk`).
    RiskState,
    /// `rcl_interfaces/msg/ParameterEvent` (`/parameter_events`).
    ParameterEvent,
    /// `diagnostic_msgs/msg/DiagnosticArray` (`/diagnostics`).
    DiagnosticArray,
    /// `visualization_msgs/msg/MarkerArray` (`/riskshare/markers`).
    MarkerArray,
}

impl MsgType {
    /// Every type, in the order the writer registers their schemas.
    pub const ALL: [MsgType; 9] = [
        MsgType::Clock,
        MsgType::AgentSpec,
        MsgType::Odometry,
        MsgType::TwistStamped,
        MsgType::AccelStamped,
        MsgType::RiskState,
        MsgType::ParameterEvent,
        MsgType::DiagnosticArray,
        MsgType::MarkerArray,
    ];

    /// The full ROS 2 type name, as rosbag2 writes it in the schema name.
    pub fn name(self) -> &'static str {
        match self {
            MsgType::Odometry => "nav_msgs/msg/Odometry",
            MsgType::TwistStamped => "geometry_msgs/msg/TwistStamped",
            MsgType::AccelStamped => "geometry_msgs/msg/AccelStamped",
            MsgType::Clock => "rosgraph_msgs/msg/Clock",
            MsgType::AgentSpec => "riskshare_msgs/msg/AgentSpec",
            MsgType::RiskState => "riskshare_msgs/msg/RiskState",
            MsgType::ParameterEvent => "rcl_interfaces/msg/ParameterEvent",
            MsgType::DiagnosticArray => "diagnostic_msgs/msg/DiagnosticArray",
            MsgType::MarkerArray => "visualization_msgs/msg/MarkerArray",
        }
    }

    /// The type of a schema name, if riskshare knows it.
    pub fn from_name(name: &str) -> Option<MsgType> {
        MsgType::ALL.into_iter().find(|t| t.name() == name)
    }

    /// The complete `ros2msg` schema text: own definition, then every dependency.
    pub fn schema_text(self) -> String {
        let (own, deps): (&str, &[(&str, &str)]) = match self {
            MsgType::Odometry => (
                ODOMETRY,
                &[
                    ("std_msgs/Header", HEADER),
                    ("builtin_interfaces/Time", TIME),
                    ("geometry_msgs/PoseWithCovariance", POSE_WITH_COVARIANCE),
                    ("geometry_msgs/Pose", POSE),
                    ("geometry_msgs/Point", POINT),
                    ("geometry_msgs/Quaternion", QUATERNION),
                    ("geometry_msgs/TwistWithCovariance", TWIST_WITH_COVARIANCE),
                    ("geometry_msgs/Twist", TWIST),
                    ("geometry_msgs/Vector3", VECTOR3),
                ],
            ),
            MsgType::TwistStamped => (
                TWIST_STAMPED,
                &[
                    ("std_msgs/Header", HEADER),
                    ("builtin_interfaces/Time", TIME),
                    ("geometry_msgs/Twist", TWIST),
                    ("geometry_msgs/Vector3", VECTOR3),
                ],
            ),
            MsgType::AccelStamped => (
                ACCEL_STAMPED,
                &[
                    ("std_msgs/Header", HEADER),
                    ("builtin_interfaces/Time", TIME),
                    ("geometry_msgs/Accel", ACCEL),
                    ("geometry_msgs/Vector3", VECTOR3),
                ],
            ),
            MsgType::Clock => (CLOCK, &[("builtin_interfaces/Time", TIME)]),
            MsgType::AgentSpec => (
                AGENT_SPEC,
                &[
                    ("std_msgs/Header", HEADER),
                    ("builtin_interfaces/Time", TIME),
                ],
            ),
            MsgType::RiskState => (
                RISK_STATE,
                &[
                    ("std_msgs/Header", HEADER),
                    ("builtin_interfaces/Time", TIME),
                    ("geometry_msgs/Vector3", VECTOR3),
                ],
            ),
            MsgType::ParameterEvent => (
                PARAMETER_EVENT,
                &[
                    ("builtin_interfaces/Time", TIME),
                    ("rcl_interfaces/Parameter", PARAMETER),
                    ("rcl_interfaces/ParameterValue", PARAMETER_VALUE),
                ],
            ),
            MsgType::DiagnosticArray => (
                DIAGNOSTIC_ARRAY,
                &[
                    ("std_msgs/Header", HEADER),
                    ("builtin_interfaces/Time", TIME),
                    ("diagnostic_msgs/DiagnosticStatus", DIAGNOSTIC_STATUS),
                    ("diagnostic_msgs/KeyValue", KEY_VALUE),
                ],
            ),
            MsgType::MarkerArray => (
                MARKER_ARRAY,
                &[
                    ("visualization_msgs/Marker", MARKER),
                    ("std_msgs/Header", HEADER),
                    ("builtin_interfaces/Time", TIME),
                    ("geometry_msgs/Pose", POSE),
                    ("geometry_msgs/Point", POINT),
                    ("geometry_msgs/Quaternion", QUATERNION),
                    ("geometry_msgs/Vector3", VECTOR3),
                    ("std_msgs/ColorRGBA", COLOR_RGBA),
                    ("builtin_interfaces/Duration", DURATION),
                    ("sensor_msgs/CompressedImage", COMPRESSED_IMAGE),
                    ("visualization_msgs/UVCoordinate", UV_COORDINATE),
                    ("visualization_msgs/MeshFile", MESH_FILE),
                ],
            ),
        };
        let mut text = String::from(own);
        for (name, body) in deps {
            if !text.ends_with('\n') {
                text.push('\n');
            }
            text.push_str(SEPARATOR);
            text.push_str("\nMSG: ");
            text.push_str(name);
            text.push('\n');
            text.push_str(body);
        }
        text
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Splits a schema text into (type name, field lines without comments or blanks).
    fn sections(text: &str) -> Vec<(String, Vec<String>)> {
        let mut out = vec![(String::new(), Vec::new())];
        for line in text.lines() {
            if line == SEPARATOR {
                out.push((String::new(), Vec::new()));
                continue;
            }
            let last = out.last_mut().expect("at least one section");
            if let Some(name) = line.strip_prefix("MSG: ") {
                last.0 = name.to_string();
                continue;
            }
            let field = line.split('#').next().unwrap_or("").trim();
            if !field.is_empty() {
                last.1
                    .push(field.split_whitespace().collect::<Vec<_>>().join(" "));
            }
        }
        out
    }

    #[test]
    fn every_referenced_type_has_exactly_one_definition_section() {
        for t in MsgType::ALL {
            let text = t.schema_text();
            let secs = sections(&text);
            let defined: Vec<&str> = secs[1..].iter().map(|s| s.0.as_str()).collect();
            let mut dedup = defined.clone();
            dedup.sort();
            dedup.dedup();
            assert_eq!(
                dedup.len(),
                defined.len(),
                "{}: duplicate section",
                t.name()
            );
            // Every non-builtin field type must resolve to a section.
            let pkg_of = |sec: &str, own: &str| -> String {
                let n = if sec.is_empty() { own } else { sec };
                n.split('/').next().unwrap_or("").to_string()
            };
            for (sec, fields) in &secs {
                for f in fields {
                    let ty = f.split(' ').next().unwrap_or("");
                    if f.contains('=') && !ty.contains('/') {
                        continue; // a constant of a builtin type
                    }
                    let base = ty.split('[').next().unwrap_or("");
                    let builtin = [
                        "bool", "byte", "char", "float32", "float64", "int8", "uint8", "int16",
                        "uint16", "int32", "uint32", "int64", "uint64", "string", "wstring",
                    ];
                    if builtin.contains(&base) {
                        continue;
                    }
                    let full = if base.contains('/') {
                        base.to_string()
                    } else {
                        format!("{}/{}", pkg_of(sec, t.name()), base)
                    };
                    assert!(
                        defined.contains(&full.as_str()),
                        "{}: field type {full} has no MSG section",
                        t.name()
                    );
                }
            }
        }
    }

    #[test]
    fn odometry_fields_are_the_canonical_ones() {
        let secs = sections(&MsgType::Odometry.schema_text());
        assert_eq!(
            secs[0].1,
            vec![
                "std_msgs/Header header",
                "string child_frame_id",
                "geometry_msgs/PoseWithCovariance pose",
                "geometry_msgs/TwistWithCovariance twist"
            ]
        );
        let quat = secs.iter().find(|s| s.0 == "geometry_msgs/Quaternion");
        assert_eq!(
            quat.map(|s| s.1.clone()),
            Some(vec![
                "float64 x 0".to_string(),
                "float64 y 0".into(),
                "float64 z 0".into(),
                "float64 w 1".into()
            ])
        );
    }

    #[test]
    fn own_types_embed_the_package_msg_files() {
        assert!(
            MsgType::RiskState
                .schema_text()
                .starts_with(include_str!("../../msgs/msg/RiskState.msg"))
        );
        assert!(
            MsgType::AgentSpec
                .schema_text()
                .contains("float64[4] noise_cov")
        );
        let spec = MsgType::AgentSpec.schema_text();
        for line in [
            "uint8 DOUBLE_INTEGRATOR=1",
            "uint8 dynamics",
            "float64 a_max",
            "float64 gamma2",
            "float64 dt",
        ] {
            assert!(spec.contains(line), "AgentSpec schema lacks {line:?}");
        }
    }

    #[test]
    fn accel_stamped_fields_are_the_canonical_ones() {
        let secs = sections(&MsgType::AccelStamped.schema_text());
        assert_eq!(secs[0].1, vec!["std_msgs/Header header", "Accel accel"]);
        let accel = secs.iter().find(|s| s.0 == "geometry_msgs/Accel");
        assert_eq!(
            accel.map(|s| s.1.clone()),
            Some(vec!["Vector3 linear".to_string(), "Vector3 angular".into()])
        );
    }

    #[test]
    fn marker_fields_are_the_canonical_jazzy_ones() {
        let secs = sections(&MsgType::MarkerArray.schema_text());
        assert_eq!(secs[0].1, vec!["Marker[] markers"]);
        let marker = secs
            .iter()
            .find(|s| s.0 == "visualization_msgs/Marker")
            .map(|s| s.1.clone())
            .unwrap_or_default();
        let fields: Vec<&str> = marker
            .iter()
            .filter(|f| !f.contains('='))
            .map(String::as_str)
            .collect();
        // visualization_msgs/msg/Marker.msg of ros2/common_interfaces (Jazzy, Kilted).
        assert_eq!(
            fields,
            vec![
                "std_msgs/Header header",
                "string ns",
                "int32 id",
                "int32 type",
                "int32 action",
                "geometry_msgs/Pose pose",
                "geometry_msgs/Vector3 scale",
                "std_msgs/ColorRGBA color",
                "builtin_interfaces/Duration lifetime",
                "bool frame_locked",
                "geometry_msgs/Point[] points",
                "std_msgs/ColorRGBA[] colors",
                "string texture_resource",
                "sensor_msgs/CompressedImage texture",
                "UVCoordinate[] uv_coordinates",
                "string text",
                "string mesh_resource",
                "MeshFile mesh_file",
                "bool mesh_use_embedded_materials",
            ]
        );
        for constant in ["int32 CYLINDER=3", "int32 LINE_LIST=5", "int32 DELETE=2"] {
            assert!(marker.iter().any(|f| f == constant), "{constant}");
        }
        let uv = secs
            .iter()
            .find(|s| s.0 == "visualization_msgs/UVCoordinate");
        assert_eq!(
            uv.map(|s| s.1.clone()),
            Some(vec!["float32 u".to_string(), "float32 v".into()])
        );
    }

    #[test]
    fn type_names_round_trip_and_unknown_names_are_rejected() {
        for t in MsgType::ALL {
            assert_eq!(MsgType::from_name(t.name()), Some(t));
        }
        assert_eq!(MsgType::from_name("std_msgs/msg/String"), None);
    }
}
