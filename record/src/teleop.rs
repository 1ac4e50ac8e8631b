//! A live client's `geometry_msgs/Twist` on [`TELEOP_TOPIC`] (Foxglove's Teleop panel) as the
//! velocity it asks for: decoded here, handed to the supervisor, which publishes it as an
//! operator command with its deadman ([`supervisor::recorder::Recorder::take_teleop`]).

pub use supervisor::recorder::{TELEOP_TOPIC, TeleopTwist};

/// The schema names a Twist comes under (ROS 1 and ROS 2 spellings).
const TWIST_SCHEMAS: [&str; 2] = ["geometry_msgs/Twist", "geometry_msgs/msg/Twist"];

/// Why a client's Twist was not taken.
#[derive(Debug, PartialEq, Eq)]
pub enum Refused {
    /// It does not decode, or its values are not finite.
    Malformed(String),
}

/// Whether a client channel carries teleop Twists.
pub fn is_teleop(topic: &str, schema_name: &str) -> bool {
    topic == TELEOP_TOPIC && TWIST_SCHEMAS.contains(&schema_name)
}

/// The Twist in `payload`, encoded as `encoding` (`json`: the Teleop panel's with a JSON
/// server; `cdr`: ROS 2's, little- or big-endian): `linear.x`, `linear.y`, `angular.z`.
pub fn decode(encoding: &str, payload: &[u8]) -> Result<TeleopTwist, Refused> {
    let [lx, ly, _, _, _, az] = match encoding {
        "json" => json(payload)?,
        "cdr" => cdr(payload)?,
        other => return Err(Refused::Malformed(format!("encoding {other}"))),
    };
    if ![lx, ly, az].iter().all(|v| v.is_finite()) {
        return Err(Refused::Malformed("a value that is not finite".into()));
    }
    Ok(TeleopTwist {
        forward_mps: lx,
        lateral_mps: ly,
        yaw_rate_rad_s: az,
    })
}

fn json(payload: &[u8]) -> Result<[f64; 6], Refused> {
    let v: serde_json::Value =
        serde_json::from_slice(payload).map_err(|e| Refused::Malformed(format!("JSON: {e}")))?;
    let get = |vector: &str, axis: &str| {
        // A field left out is zero, as in a ROS message.
        match &v[vector][axis] {
            serde_json::Value::Null => Ok(0.0),
            x => x
                .as_f64()
                .ok_or_else(|| Refused::Malformed(format!("{vector}.{axis} is not a number"))),
        }
    };
    Ok([
        get("linear", "x")?,
        get("linear", "y")?,
        get("linear", "z")?,
        get("angular", "x")?,
        get("angular", "y")?,
        get("angular", "z")?,
    ])
}

fn cdr(payload: &[u8]) -> Result<[f64; 6], Refused> {
    // The encapsulation header (00 01: little-endian, 00 00: big-endian), then six float64
    // aligned to 8 from the header's end.
    let little = match payload.get(..2) {
        Some([0, 1]) => true,
        Some([0, 0]) => false,
        _ => return Err(Refused::Malformed("not a plain CDR header".into())),
    };
    let body = payload
        .get(4..52)
        .ok_or_else(|| Refused::Malformed(format!("{} bytes, not 52", payload.len())))?;
    let mut out = [0.0; 6];
    for (i, chunk) in body.chunks_exact(8).enumerate() {
        let bytes: [u8; 8] = chunk.try_into().unwrap_or_default();
        out[i] = if little {
            f64::from_le_bytes(bytes)
        } else {
            f64::from_be_bytes(bytes)
        };
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_teleop_panels_json_twist_is_its_forward_lateral_and_yaw_rate() {
        let panel = br#"{"linear":{"x":0.5,"y":-0.1,"z":0},"angular":{"x":0,"y":0,"z":0.8}}"#;
        let t = decode("json", panel).expect("a Twist");
        assert_eq!(
            (t.forward_mps, t.lateral_mps, t.yaw_rate_rad_s),
            (0.5, -0.1, 0.8)
        );
        // Fields left out are zero.
        let t = decode("json", br#"{"angular":{"z":-1.0}}"#).expect("a Twist");
        assert_eq!((t.forward_mps, t.yaw_rate_rad_s), (0.0, -1.0));
    }

    #[test]
    fn a_ros2_cdr_twist_decodes_in_either_byte_order() {
        let values = [0.3, 0.0, 0.0, 0.0, 0.0, -0.4];
        let mut le = vec![0, 1, 0, 0];
        let mut be = vec![0, 0, 0, 0];
        for v in values {
            le.extend_from_slice(&f64::to_le_bytes(v));
            be.extend_from_slice(&f64::to_be_bytes(v));
        }
        for payload in [le, be] {
            let t = decode("cdr", &payload).expect("a Twist");
            assert_eq!((t.forward_mps, t.yaw_rate_rad_s), (0.3, -0.4));
        }
    }

    #[test]
    fn a_malformed_or_non_finite_twist_is_refused_with_its_reason() {
        assert!(matches!(decode("json", b"{"), Err(Refused::Malformed(_))));
        assert!(matches!(
            decode("json", br#"{"linear":{"x":"fast"}}"#),
            Err(Refused::Malformed(m)) if m.contains("linear.x")
        ));
        assert!(matches!(
            decode("cdr", &[0, 1, 0, 0, 1]),
            Err(Refused::Malformed(_))
        ));
        let mut nan = vec![0, 1, 0, 0];
        for v in [f64::NAN, 0.0, 0.0, 0.0, 0.0, 0.0] {
            nan.extend_from_slice(&v.to_le_bytes());
        }
        assert!(matches!(decode("cdr", &nan), Err(Refused::Malformed(_))));
        assert!(matches!(
            decode("protobuf", b""),
            Err(Refused::Malformed(_))
        ));
        assert!(is_teleop("/cmd_vel", "geometry_msgs/msg/Twist"));
        assert!(!is_teleop("/cmd_vel", "std_msgs/String"));
        assert!(!is_teleop("/tf", "geometry_msgs/Twist"));
    }
}
