//! The contract as data: every wire type's layout (each field's offset, size and type, from the
//! compiler, with its doc comment from this crate's source) and every wire enum's values. The
//! tables of `docs/contract.md` and the Python package's ctypes structs are generated from it
//! (`tools contract`), and tests compare both with it.

use crate::*;

/// One field of a wire type.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct FieldLayout {
    pub name: &'static str,
    /// Bytes from the start of the type.
    pub offset: usize,
    pub size: usize,
    /// Its Rust type as written in the contract: `f64`, `[f64; 12]`, `Header`.
    pub rust_type: String,
    /// Its doc comment (units, frame), one line.
    pub doc: String,
}

/// One `#[repr(C)]` wire type.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct TypeLayout {
    pub name: &'static str,
    /// The iceoryx2 type name of a sample type (`#[type_name]`); none for a nested struct.
    pub type_name: Option<&'static str>,
    pub size: usize,
    pub align: usize,
    pub doc: String,
    pub fields: Vec<FieldLayout>,
}

/// One wire enum (sent as `u32`).
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct EnumValues {
    pub name: &'static str,
    pub values: Vec<(String, u32)>,
}

/// Bit flags of a `flags` field.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct FlagBits {
    /// The module that names them (`header_flags`).
    pub name: &'static str,
    pub bits: Vec<(&'static str, u32)>,
}

fn size_of_field<T, F>(_: fn(&T) -> &F) -> usize {
    core::mem::size_of::<F>()
}

fn type_of_field<T, F>(_: fn(&T) -> &F) -> String {
    core::any::type_name::<F>().replace("shm_types::", "")
}

/// The layout of a wire type; the pattern binding every field fails to compile when a field
/// is added to the type and not here.
macro_rules! layout {
    ($t:ident, $type_name:expr, [$($f:ident),* $(,)?]) => {{
        #[allow(dead_code)]
        fn every_field_is_listed(v: $t) {
            let $t { $($f: _),* } = v;
        }
        TypeLayout {
            name: stringify!($t),
            type_name: $type_name,
            size: core::mem::size_of::<$t>(),
            align: core::mem::align_of::<$t>(),
            doc: type_doc(stringify!($t)),
            fields: vec![$(FieldLayout {
                name: stringify!($f),
                offset: core::mem::offset_of!($t, $f),
                size: size_of_field(|v: &$t| &v.$f),
                rust_type: type_of_field(|v: &$t| &v.$f),
                doc: field_doc(stringify!($t), stringify!($f)),
            }),*],
        }
    }};
}

/// Every wire type, nested structs before the types that hold them.
pub fn layouts() -> Vec<TypeLayout> {
    vec![
        layout!(ProducerId, None, [kind, instance]),
        layout!(
            Provenance,
            None,
            [
                sensor_tick,
                sensor_stamp_ns,
                estimate_tick,
                estimate_stamp_ns,
                plan_tick,
                plan_stamp_ns,
                plan_instance,
                _pad
            ]
        ),
        layout!(
            Header,
            None,
            [
                tick,
                sim_time_s,
                stamp_ns,
                producer,
                contract_version,
                compute_ns,
                inputs,
                flags,
                _pad
            ]
        ),
        layout!(JointState, None, [position_rad, velocity_rad_s, torque_nm]),
        layout!(
            Imu,
            None,
            [
                orientation_wxyz,
                angular_velocity_rad_s,
                linear_acceleration_mps2
            ]
        ),
        layout!(
            SensorSample,
            Some("qv::SensorSample"),
            [header, joints, imu, foot_force_n]
        ),
        layout!(
            GroundTruth,
            Some("qv::GroundTruth"),
            [
                header,
                trunk_position_m,
                trunk_orientation_wxyz,
                trunk_linear_velocity_mps,
                trunk_angular_velocity_rad_s,
                foot_position_m,
                foot_normal_force_n,
                joints,
                terrain_height_m,
                flags,
                _pad,
                late_commands,
                watchdog_ticks,
                applied_command_stamp_ns,
                applied_at_ns
            ]
        ),
        layout!(
            StateEstimate,
            Some("qv::StateEstimate"),
            [
                header,
                position_m,
                orientation_wxyz,
                linear_velocity_mps,
                angular_velocity_rad_s,
                foot_position_body_m,
                foot_position_world_m,
                joints,
                foot_force_n,
                contact,
                flags
            ]
        ),
        layout!(
            PlanSample,
            Some("qv::PlanSample"),
            [
                header,
                gait,
                _pad,
                forward_mps,
                lateral_mps,
                yaw_rate_rad_s,
                height_m,
                step_height_m,
                stance_s,
                swing_s,
                valid_for_s,
                next_tick,
                yaw_absolute,
                exploratory,
                yaw_rad,
                foothold_offset_m,
                k_fx,
                k_fy,
                k_sw_mps,
                s_tci_m,
                planned_speed_mps
            ]
        ),
        layout!(
            JointCommand,
            Some("qv::JointCommand"),
            [header, mode, _pad, torque_nm]
        ),
        layout!(
            TerrainPatch,
            Some("qv::TerrainPatch"),
            [header, center_m, cell_m, height_m]
        ),
        layout!(
            ProcessStatus,
            Some("qv::ProcessStatus"),
            [
                header,
                state,
                _pad,
                pid,
                cycles,
                rejected_samples,
                late_samples,
                max_compute_ns,
                total_compute_ns,
                faults_applied,
                overruns,
                stage_total_compute_ns,
                stage_max_compute_ns
            ]
        ),
        layout!(
            Control,
            Some("qv::Control"),
            [
                header,
                mode,
                active_planner,
                active_from_tick,
                previous_planner,
                active_vmc,
                active_estimator,
                down,
                from_tick
            ]
        ),
        layout!(
            LockstepRelease,
            Some("qv::LockstepRelease"),
            [header, through_tick]
        ),
        layout!(
            FaultOrder,
            Some("qv::FaultOrder"),
            [header, target, kind, corruption, from_tick, ticks, delay_us]
        ),
        layout!(
            CtlRequest,
            Some("qv::CtlRequest"),
            [contract_version, command, process, path, program]
        ),
        layout!(CtlResponse, Some("qv::CtlResponse"), [ok, _pad, text]),
    ]
}

fn values<E: WireEnum + core::fmt::Debug>(name: &'static str) -> EnumValues {
    EnumValues {
        name,
        values: E::ALL
            .iter()
            .map(|v| (format!("{v:?}"), v.to_wire()))
            .collect(),
    }
}

/// Every wire enum and its values.
pub fn enums() -> Vec<EnumValues> {
    vec![
        values::<ProducerKind>("ProducerKind"),
        values::<Gait>("Gait"),
        values::<ControlMode>("ControlMode"),
        values::<ProcessState>("ProcessState"),
        values::<SystemMode>("SystemMode"),
        values::<FaultKind>("FaultKind"),
        values::<Corruption>("Corruption"),
        values::<CtlCommand>("CtlCommand"),
    ]
}

/// Every flag bit.
pub fn flags() -> Vec<FlagBits> {
    vec![
        FlagBits {
            name: "header_flags",
            bits: vec![("WITHHELD", header_flags::WITHHELD)],
        },
        FlagBits {
            name: "truth_flags",
            bits: vec![
                ("WATCHDOG", truth_flags::WATCHDOG),
                ("COMMAND_HELD", truth_flags::COMMAND_HELD),
            ],
        },
        FlagBits {
            name: "estimate_flags",
            bits: vec![
                ("PREDICTED", estimate_flags::PREDICTED),
                ("FROM_TRUTH", estimate_flags::FROM_TRUTH),
            ],
        },
    ]
}

/// This crate's source: the doc comments of the types and fields.
const SOURCE: &str = include_str!("lib.rs");

/// Doc lines gathered since the last item, joined, rustdoc links reduced to their text.
fn joined(lines: &[&str]) -> String {
    lines
        .iter()
        .map(|l| l.trim())
        .collect::<Vec<_>>()
        .join(" ")
        .replace("[`", "`")
        .replace("`]", "`")
}

fn type_doc(ty: &str) -> String {
    let mut doc: Vec<&str> = Vec::new();
    for line in SOURCE.lines() {
        let t = line.trim_start();
        if let Some(d) = t.strip_prefix("///") {
            doc.push(d);
        } else if t.starts_with("#[") {
        } else if t == format!("pub struct {ty} {{") {
            return joined(&doc);
        } else {
            doc.clear();
        }
    }
    String::new()
}

fn field_doc(ty: &str, field: &str) -> String {
    let mut inside = false;
    let mut doc: Vec<&str> = Vec::new();
    for line in SOURCE.lines() {
        let t = line.trim_start();
        if t == format!("pub struct {ty} {{") {
            inside = true;
        } else if inside && t.starts_with('}') {
            break;
        } else if inside && let Some(d) = t.strip_prefix("///") {
            doc.push(d);
        } else if inside && t.starts_with(&format!("pub {field}:")) {
            return joined(&doc);
        } else if inside && !t.starts_with("#[") {
            doc.clear();
        }
    }
    String::new()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_field_is_laid_out_without_a_gap_the_compiler_did_not_need() {
        for t in layouts() {
            let mut end = 0;
            for f in &t.fields {
                let gap = f.offset - end;
                // A gap is alignment padding only: smaller than the field's alignment (≤ 8).
                assert!(gap < 8, "{}.{}: {gap} bytes unaccounted", t.name, f.name);
                end = f.offset + f.size;
            }
            assert!(
                t.size - end < t.align,
                "{}: tail of {}",
                t.name,
                t.size - end
            );
        }
    }

    #[test]
    fn every_public_field_has_its_doc_or_is_padding() {
        let undocumented: Vec<String> = layouts()
            .iter()
            .flat_map(|t| {
                t.fields
                    .iter()
                    .filter(|f| f.doc.is_empty() && !f.name.starts_with('_'))
                    .map(move |f| format!("{}.{}", t.name, f.name))
            })
            .collect();
        // Fields whose name and type say it all (documented by the type's doc instead).
        let self_evident = [
            "ProducerId.instance",
            "Provenance.sensor_tick",
            "Provenance.estimate_tick",
            "Provenance.estimate_stamp_ns",
            "Provenance.plan_tick",
            "Provenance.plan_stamp_ns",
            "SensorSample.header",
            "SensorSample.joints",
            "SensorSample.imu",
            "GroundTruth.header",
            "GroundTruth.joints",
            "StateEstimate.header",
            "PlanSample.header",
            "PlanSample.k_fy",
            "JointCommand.header",
            "TerrainPatch.header",
            "ProcessStatus.header",
            "Control.header",
            "LockstepRelease.header",
            "FaultOrder.header",
            "FaultOrder.from_tick",
            "FaultOrder.ticks",
            "CtlRequest.contract_version",
            "Header.producer",
            "Header.contract_version",
            "Header.inputs",
            "GroundTruth.applied_at_ns",
        ];
        let missing: Vec<&String> = undocumented
            .iter()
            .filter(|f| !self_evident.contains(&f.as_str()))
            .collect();
        assert!(missing.is_empty(), "undocumented: {missing:?}");
    }

    #[test]
    fn the_header_doc_is_read_from_the_source() {
        let h = &layouts()[2];
        assert_eq!(h.name, "Header");
        assert_eq!(h.doc, "The header every sample starts with.");
        let tick = &h.fields[0];
        assert_eq!(
            (tick.name, tick.offset, tick.size, tick.rust_type.as_str()),
            ("tick", 0, 8, "u64")
        );
        assert!(tick.doc.starts_with("Simulation tick"), "{}", tick.doc);
    }
}
