//! The names a ROS 2 node on rmw_zenoh reads (rmw_zenoh's docs/design.md, "Topic and Service
//! name mapping"; "Graph Cache"): a topic's key `<domain_id>/<topic>/<type>/<type hash>`, the
//! liveliness tokens `@ros2_lv/…` of the node and of each publisher, the RIHS01 type hash of
//! REP 2011 and the attachment of every message (sequence number, source timestamp, gid).

use sha2::{Digest, Sha256};
use shm_types::spec::{ROS2_PACKAGE, Ros2Type, ros2_hash_json, ros2_type};

/// The liveliness tokens' admin space.
pub const LIVELINESS: &str = "@ros2_lv";
/// An empty enclave or namespace in a token.
const EMPTY: &str = "%";
/// The node the bridge declares itself as.
pub const NODE_NAME: &str = "qv_bridge";

/// `RIHS01_<sha256 hex>` of a type description and the types it refers to (REP 2011).
pub fn rihs01(root: &Ros2Type, referenced: &[Ros2Type]) -> String {
    let digest = Sha256::digest(ros2_hash_json(root, referenced).as_bytes());
    let hex: String = digest.iter().map(|b| format!("{b:02x}")).collect();
    format!("RIHS01_{hex}")
}

/// The ROS 2 identity of a contract wire type: `qv_msgs::msg::dds_::SensorSample_` (rmw_zenoh's
/// DDS-style type name) and its RIHS01 hash.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct TypeId {
    pub dds_name: String,
    pub hash: String,
}

impl TypeId {
    pub fn of(wire_type: &str) -> Option<Self> {
        let (root, referenced) = ros2_type(wire_type)?;
        Some(Self {
            dds_name: format!("{ROS2_PACKAGE}::msg::dds_::{wire_type}_"),
            hash: rihs01(&root, &referenced),
        })
    }
}

/// `/` → `%`: rmw_zenoh's mangling of names inside a liveliness token.
fn mangle(name: &str) -> String {
    name.replace('/', "%")
}

/// A topic's data key: `<domain_id>/<topic without its leading slash>/<type>/<hash>`.
pub fn topic_key(domain_id: u32, topic: &str, ty: &TypeId) -> String {
    format!(
        "{domain_id}/{}/{}/{}",
        topic.trim_matches('/'),
        ty.dds_name,
        ty.hash
    )
}

/// The QoS of the bridge's publishers in a token, as rmw_zenoh writes it
/// (`reliability:durability:history,depth:deadline:lifespan:liveliness`): best effort (a remote
/// reader of a 1 kHz stream wants the newest), volatile, keep last 10.
pub const QOS: &str = "2::,10:,:,:,,";

/// The node's liveliness token.
pub fn node_token(domain_id: u32, zid: &str, node_id: u32) -> String {
    format!("{LIVELINESS}/{domain_id}/{zid}/{node_id}/{node_id}/NN/{EMPTY}/{EMPTY}/{NODE_NAME}")
}

/// A publisher's liveliness token (entity kind `MP`).
pub fn publisher_token(
    domain_id: u32,
    zid: &str,
    node_id: u32,
    entity_id: u32,
    topic: &str,
    ty: &TypeId,
) -> String {
    format!(
        "{LIVELINESS}/{domain_id}/{zid}/{node_id}/{entity_id}/MP/{EMPTY}/{EMPTY}/{NODE_NAME}/{}/{}/{}/{QOS}",
        mangle(topic),
        mangle(&ty.dds_name),
        ty.hash
    )
}

/// A publisher's gid: 16 bytes, unique in the system (rmw_zenoh takes a hash of the session's
/// id and the entity's; here the session id's bytes with the entity id in the last four).
pub fn gid(zid: &[u8; 16], entity_id: u32) -> [u8; 16] {
    let mut g = *zid;
    g[12..].copy_from_slice(&entity_id.to_le_bytes());
    g
}

/// The attachment of every message: sequence number, source timestamp (ns since the epoch),
/// the publisher's gid, in zenoh's serialization (as rmw_zenoh_cpp writes and reads it).
pub fn attachment(sequence_number: i64, source_timestamp_ns: i64, gid: &[u8; 16]) -> Vec<u8> {
    let mut s = zenoh_ext::ZSerializer::new();
    s.serialize(sequence_number);
    s.serialize(source_timestamp_ns);
    s.serialize(gid);
    s.finish().to_bytes().into_owned()
}

#[cfg(test)]
mod tests {
    use super::*;
    use shm_types::spec::{ROS2_ARRAY, ROS2_NESTED, Ros2Field};

    fn field(name: &str, type_id: u8, capacity: u64, nested: &str) -> Ros2Field {
        Ros2Field {
            name: name.into(),
            type_id,
            capacity,
            nested_type_name: nested.into(),
        }
    }

    fn ty(name: &str, fields: Vec<Ros2Field>) -> Ros2Type {
        Ros2Type {
            type_name: name.into(),
            fields,
        }
    }

    const FLOAT64: u8 = 11;

    #[test]
    fn the_hash_of_std_msgs_string_is_the_one_ros_2_publishes() {
        let string = ty("std_msgs/msg/String", vec![field("data", 17, 0, "")]);
        assert_eq!(
            rihs01(&string, &[]),
            "RIHS01_df668c740482bbd48fb39d76a70dfd4bd59db1288021743503259e948f6b1a18"
        );
    }

    #[test]
    fn the_hash_of_sensor_msgs_imu_with_arrays_and_nested_types_is_ros_2s() {
        let xyz = |name: &str, w: bool| {
            let mut f: Vec<_> = ["x", "y", "z"]
                .iter()
                .map(|n| field(n, FLOAT64, 0, ""))
                .collect();
            if w {
                f.push(field("w", FLOAT64, 0, ""));
            }
            ty(name, f)
        };
        let imu = ty(
            "sensor_msgs/msg/Imu",
            vec![
                field("header", ROS2_NESTED, 0, "std_msgs/msg/Header"),
                field(
                    "orientation",
                    ROS2_NESTED,
                    0,
                    "geometry_msgs/msg/Quaternion",
                ),
                field("orientation_covariance", FLOAT64 + ROS2_ARRAY, 9, ""),
                field(
                    "angular_velocity",
                    ROS2_NESTED,
                    0,
                    "geometry_msgs/msg/Vector3",
                ),
                field("angular_velocity_covariance", FLOAT64 + ROS2_ARRAY, 9, ""),
                field(
                    "linear_acceleration",
                    ROS2_NESTED,
                    0,
                    "geometry_msgs/msg/Vector3",
                ),
                field(
                    "linear_acceleration_covariance",
                    FLOAT64 + ROS2_ARRAY,
                    9,
                    "",
                ),
            ],
        );
        // Given out of order: the hash sorts them by name.
        let referenced = [
            ty(
                "std_msgs/msg/Header",
                vec![
                    field("stamp", ROS2_NESTED, 0, "builtin_interfaces/msg/Time"),
                    field("frame_id", 17, 0, ""),
                ],
            ),
            xyz("geometry_msgs/msg/Vector3", false),
            xyz("geometry_msgs/msg/Quaternion", true),
            ty(
                "builtin_interfaces/msg/Time",
                vec![field("sec", 6, 0, ""), field("nanosec", 7, 0, "")],
            ),
        ];
        assert_eq!(
            rihs01(&imu, &referenced),
            "RIHS01_7d9a00ff131080897a5ec7e26e315954b8eae3353c3f995c55faf71574000b5b"
        );
    }

    #[test]
    fn every_contract_type_has_a_ros_2_name_and_hash() {
        for (_, wire) in supervisor_topics() {
            let t = TypeId::of(wire).unwrap_or_else(|| panic!("{wire}"));
            assert_eq!(t.dds_name, format!("qv_msgs::msg::dds_::{wire}_"));
            assert_eq!(t.hash.len(), "RIHS01_".len() + 64, "{t:?}");
        }
        let sensors = TypeId::of("SensorSample").expect("SensorSample");
        assert_eq!(
            topic_key(0, "/sim/sensors", &sensors),
            format!(
                "0/sim/sensors/qv_msgs::msg::dds_::SensorSample_/{}",
                sensors.hash
            )
        );
    }

    fn supervisor_topics() -> [(&'static str, &'static str); 3] {
        [
            ("/sim/sensors", "SensorSample"),
            ("/estimator/estimate", "StateEstimate"),
            ("/vmc/command", "JointCommand"),
        ]
    }

    #[test]
    fn tokens_mangle_the_names_and_carry_the_qos() {
        let t = TypeId::of("SensorSample").expect("SensorSample");
        let token = publisher_token(0, "abc", 0, 3, "/sim/sensors", &t);
        let parts: Vec<&str> = token.split('/').collect();
        assert_eq!(parts.len(), 13, "{token}");
        assert_eq!(
            &parts[..10],
            &[
                "@ros2_lv",
                "0",
                "abc",
                "0",
                "3",
                "MP",
                "%",
                "%",
                NODE_NAME,
                "%sim%sensors"
            ]
        );
        assert_eq!(parts[10], "qv_msgs::msg::dds_::SensorSample_");
        assert_eq!(parts[12], QOS);
        assert_eq!(
            node_token(0, "abc", 0),
            "@ros2_lv/0/abc/0/0/NN/%/%/qv_bridge"
        );
    }

    #[test]
    fn the_attachment_is_two_int64_then_the_gid_with_its_length() {
        let a = attachment(7, -1, &[9; 16]);
        assert_eq!(a.len(), 8 + 8 + 1 + 16);
        assert_eq!(&a[..8], &7i64.to_le_bytes());
        assert_eq!(&a[8..16], &(-1i64).to_le_bytes());
        assert_eq!(a[16], 16);
        assert_eq!(&a[17..], &[9; 16]);
    }
}
