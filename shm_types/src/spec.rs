//! The contract as data: every wire type's layout (each field's offset, size and type, from the
//! compiler, with its doc comment from this crate's source) and every wire enum's values. The
//! tables of `docs/contract.md` and the Python package's ctypes structs are generated from it
//! (`supervisor contract`), and tests compare both with it.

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

pub(crate) fn size_of_field<T, F>(_: fn(&T) -> &F) -> usize {
    core::mem::size_of::<F>()
}

pub(crate) fn type_of_field<T, F>(_: fn(&T) -> &F) -> String {
    core::any::type_name::<F>().replace("shm_types::", "")
}

/// A wire type's layout, from its one field list ([`wire_type!`](crate::wire)).
pub trait WireType {
    fn layout() -> TypeLayout;
}

/// Every wire type, nested structs before the types that hold them.
pub fn layouts() -> Vec<TypeLayout> {
    vec![
        ProducerId::layout(),
        Provenance::layout(),
        Header::layout(),
        JointState::layout(),
        Imu::layout(),
        SensorSample::layout(),
        GroundTruth::layout(),
        StateEstimate::layout(),
        PlanSample::layout(),
        JointCommand::layout(),
        TerrainPatch::layout(),
        ProcessStatus::layout(),
        Control::layout(),
        LockstepRelease::layout(),
        FaultOrder::layout(),
        OperatorCommand::layout(),
        CtlRequest::layout(),
        CtlResponse::layout(),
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
        values::<OperatorAfter>("OperatorAfter"),
        values::<ControlMode>("ControlMode"),
        values::<ProcessState>("ProcessState"),
        values::<Awaits>("Awaits"),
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
                ("SLIPPING_RF", estimate_flags::slipping(crate::Leg::RF)),
                ("SLIPPING_LF", estimate_flags::slipping(crate::Leg::LF)),
                ("SLIPPING_RH", estimate_flags::slipping(crate::Leg::RH)),
                ("SLIPPING_LH", estimate_flags::slipping(crate::Leg::LH)),
            ],
        },
    ]
}

/// The ROS 2 package the wire types are named in (`qv_msgs/msg/SensorSample`).
pub const ROS2_PACKAGE: &str = "qv_msgs";

/// A field's type, parsed from its contract spelling (`f64`, `[[f64; 3]; 4]`, `Header`).
#[derive(Clone, Debug, PartialEq, Eq)]
enum FieldType {
    Scalar { ros2: &'static str, size: usize },
    Struct(String),
    Array(Box<FieldType>, usize),
}

impl FieldType {
    fn parse(rust: &str) -> Self {
        let rust = rust.trim();
        if let Some(inner) = rust.strip_prefix('[').and_then(|r| r.strip_suffix(']')) {
            let (elem, n) = inner.rsplit_once(';').unwrap_or((inner, "1"));
            return Self::Array(Box::new(Self::parse(elem)), n.trim().parse().unwrap_or(0));
        }
        let scalar = |ros2, size| Self::Scalar { ros2, size };
        match rust {
            "f64" => scalar("float64", 8),
            "u64" => scalar("uint64", 8),
            "u32" => scalar("uint32", 4),
            "u8" => scalar("uint8", 1),
            other => Self::Struct(other.to_owned()),
        }
    }

    /// The element type and the element count, arrays of arrays flattened (ROS 2 messages
    /// have one-dimensional arrays only; rows stay in order).
    fn flat(&self) -> (&FieldType, usize) {
        match self {
            Self::Array(e, n) => {
                let (inner, m) = e.flat();
                (inner, n * m)
            }
            t => (t, 1),
        }
    }
}

/// A ROS 2 field name for a contract field (`_pad` → `pad`: ROS 2 names start with a letter).
fn ros2_field(name: &str) -> &str {
    name.trim_start_matches('_')
}

fn layout_of<'a>(all: &'a [TypeLayout], name: &str) -> Option<&'a TypeLayout> {
    all.iter().find(|t| t.name == name)
}

/// The ROS 2 message definition (`ros2msg`) of the wire type `name`, the schema under which a
/// sample's own bytes are its CDR encoding (see [`cdr_is_c_layout`]): its fields, then every
/// nested type after a separator line, as Foxglove and the ROS 2 tools read it.
pub fn ros2msg(name: &str) -> Option<String> {
    let all = layouts();
    let mut text = String::new();
    let mut nested: Vec<String> = Vec::new();
    definition(&all, layout_of(&all, name)?, &mut text, &mut nested);
    let mut i = 0;
    while i < nested.len() {
        let t = layout_of(&all, &nested[i])?;
        text.push_str(&"=".repeat(80));
        text.push_str(&format!("\nMSG: {ROS2_PACKAGE}/{}\n", t.name));
        definition(&all, t, &mut text, &mut nested);
        i += 1;
    }
    Some(text)
}

/// The `.msg` file of the wire type `name` for a ROS 2 package named [`ROS2_PACKAGE`]: its own
/// fields (nested types by their `qv_msgs/Name`, each with a file of its own), as `rosidl` reads it.
pub fn ros2msg_file(name: &str) -> Option<String> {
    let all = layouts();
    let mut text = format!("# {}\n", layout_of(&all, name)?.doc.replace('\n', "\n# "));
    definition(&all, layout_of(&all, name)?, &mut text, &mut Vec::new());
    Some(text)
}

fn definition(all: &[TypeLayout], t: &TypeLayout, text: &mut String, nested: &mut Vec<String>) {
    for f in &t.fields {
        let ty = FieldType::parse(&f.rust_type);
        let (elem, n) = ty.flat();
        let base = match elem {
            FieldType::Scalar { ros2, .. } => (*ros2).to_owned(),
            FieldType::Struct(s) => {
                if layout_of(all, s).is_some() && !nested.contains(s) {
                    nested.push(s.clone());
                }
                format!("{ROS2_PACKAGE}/{s}")
            }
            FieldType::Array(..) => unreachable!("flattened"),
        };
        let array = if matches!(ty, FieldType::Array(..)) {
            format!("[{n}]")
        } else {
            String::new()
        };
        if !f.doc.is_empty() {
            text.push_str(&format!("# {}\n", f.doc));
        }
        text.push_str(&format!("{base}{array} {}\n", ros2_field(f.name)));
    }
}

/// One field of a ROS 2 type description (REP 2011's `type_description_interfaces/Field`
/// as it is hashed: no default value).
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Ros2Field {
    pub name: String,
    /// `FieldType.type_id`: 1 a nested type, 2–22 the scalars and strings, +48 a fixed array.
    pub type_id: u8,
    /// The element count of a fixed array, else 0.
    pub capacity: u64,
    /// `pkg/msg/Type` of a nested type, else empty.
    pub nested_type_name: String,
}

/// A ROS 2 type description: `pkg/msg/Type` and its fields in order.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Ros2Type {
    pub type_name: String,
    pub fields: Vec<Ros2Field>,
}

/// `FieldType.FIELD_TYPE_NESTED_TYPE`; a fixed array of type `t` is `t + ROS2_ARRAY`.
pub const ROS2_NESTED: u8 = 1;
pub const ROS2_ARRAY: u8 = 48;

/// The text RIHS01 hashes with SHA-256 (REP 2011): `root` and the types it refers to, sorted by
/// name, as JSON with Python's `json.dumps` separators (`, ` and `: `), no default values.
pub fn ros2_hash_json(root: &Ros2Type, referenced: &[Ros2Type]) -> String {
    fn one(t: &Ros2Type) -> String {
        let fields: Vec<String> = t
            .fields
            .iter()
            .map(|f| {
                format!(
                    "{{\"name\": \"{}\", \"type\": {{\"type_id\": {}, \"capacity\": {}, \"string_capacity\": 0, \"nested_type_name\": \"{}\"}}}}",
                    f.name, f.type_id, f.capacity, f.nested_type_name
                )
            })
            .collect();
        format!(
            "{{\"type_name\": \"{}\", \"fields\": [{}]}}",
            t.type_name,
            fields.join(", ")
        )
    }
    let mut referenced: Vec<&Ros2Type> = referenced.iter().collect();
    referenced.sort_by(|a, b| a.type_name.cmp(&b.type_name));
    let referenced: Vec<String> = referenced.into_iter().map(one).collect();
    format!(
        "{{\"type_description\": {}, \"referenced_type_descriptions\": [{}]}}",
        one(root),
        referenced.join(", ")
    )
}

/// The ROS 2 type description of the wire type `name` (`qv_msgs/msg/<name>`, arrays of arrays
/// flattened as in [`ros2msg`]) and of every type it refers to.
pub fn ros2_type(name: &str) -> Option<(Ros2Type, Vec<Ros2Type>)> {
    let all = layouts();
    let describe = |t: &TypeLayout, nested: &mut Vec<String>| Ros2Type {
        type_name: format!("{ROS2_PACKAGE}/msg/{}", t.name),
        fields: t
            .fields
            .iter()
            .map(|f| {
                let ty = FieldType::parse(&f.rust_type);
                let (elem, n) = ty.flat();
                let (type_id, nested_type_name) = match elem {
                    FieldType::Scalar { ros2, .. } => (ros2_type_id(ros2), String::new()),
                    FieldType::Struct(s) => {
                        if !nested.contains(s) {
                            nested.push(s.clone());
                        }
                        (ROS2_NESTED, format!("{ROS2_PACKAGE}/msg/{s}"))
                    }
                    FieldType::Array(..) => unreachable!("flattened"),
                };
                let array = matches!(ty, FieldType::Array(..));
                Ros2Field {
                    name: ros2_field(f.name).to_owned(),
                    type_id: if array { type_id + ROS2_ARRAY } else { type_id },
                    capacity: if array { n as u64 } else { 0 },
                    nested_type_name,
                }
            })
            .collect(),
    };
    let mut nested = Vec::new();
    let root = describe(layout_of(&all, name)?, &mut nested);
    let mut referenced = Vec::new();
    let mut i = 0;
    while i < nested.len() {
        referenced.push(describe(layout_of(&all, &nested[i].clone())?, &mut nested));
        i += 1;
    }
    Some((root, referenced))
}

/// `FieldType.type_id` of a ROS 2 scalar (type_description_interfaces/msg/FieldType.msg).
fn ros2_type_id(ros2: &str) -> u8 {
    match ros2 {
        "int8" => 2,
        "uint8" => 3,
        "int16" => 4,
        "uint16" => 5,
        "int32" => 6,
        "uint32" => 7,
        "int64" => 8,
        "uint64" => 9,
        "float32" => 10,
        "float64" => 11,
        "bool" => 15,
        "byte" => 16,
        _ => 0,
    }
}

/// Every scalar of a value of type `t`, as (offset, size), in field order: from the compiler's
/// layout (`c`) or from CDR's rule (each scalar aligned to its size from the start of the data).
fn scalars(all: &[TypeLayout], t: &TypeLayout, base: usize, out: &mut Vec<(usize, usize)>) {
    for f in &t.fields {
        let ty = FieldType::parse(&f.rust_type);
        let (elem, n) = ty.flat();
        let elem_size = f.size / n.max(1);
        for i in 0..n {
            let at = base + f.offset + i * elem_size;
            match elem {
                FieldType::Scalar { size, .. } => out.push((at, *size)),
                FieldType::Struct(s) => {
                    if let Some(inner) = layout_of(all, s) {
                        scalars(all, inner, at, out);
                    }
                }
                FieldType::Array(..) => {}
            }
        }
    }
}

/// Whether the CDR encoding (little-endian, plain CDR) of the wire type `name` is its
/// `#[repr(C)]` layout byte for byte, so that a sample's bytes after the 4-byte encapsulation
/// header are its CDR message: every scalar sits where CDR's alignment puts it.
pub fn cdr_is_c_layout(name: &str) -> bool {
    let all = layouts();
    let Some(t) = layout_of(&all, name) else {
        return false;
    };
    let mut c = Vec::new();
    scalars(&all, t, 0, &mut c);
    let mut at = 0usize;
    c.iter().all(|&(offset, size)| {
        at = at.div_ceil(size) * size;
        let same = at == offset;
        at += size;
        same
    })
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

pub(crate) fn type_doc(ty: &str) -> String {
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

pub(crate) fn field_doc(ty: &str, field: &str) -> String {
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
    fn no_wire_type_has_a_padding_byte_the_contract_does_not_name() {
        for t in layouts() {
            let named: usize = t.fields.iter().map(|f| f.size).sum();
            assert_eq!(named, t.size, "{}: implicit padding", t.name);
        }
    }

    #[test]
    fn every_field_of_every_wire_type_is_made_of_plain_numbers() {
        let all = layouts();
        for t in &all {
            for f in &t.fields {
                let parsed = FieldType::parse(&f.rust_type);
                match parsed.flat().0 {
                    FieldType::Scalar { .. } => {}
                    FieldType::Struct(name) => assert!(
                        layout_of(&all, name).is_some(),
                        "{}.{}: {name} is not a wire type",
                        t.name,
                        f.name
                    ),
                    FieldType::Array(..) => unreachable!("flattened"),
                }
            }
        }
    }

    #[test]
    fn a_sample_read_back_from_its_bytes_is_itself() {
        let mut e = StateEstimate::default();
        e.header.tick = 7;
        e.position_m = [1.0, -2.0, 0.3];
        let back = StateEstimate::from_wire_bytes(e.wire_bytes()).expect("its size");
        assert_eq!(back, e);
        assert!(StateEstimate::from_wire_bytes(&e.wire_bytes()[1..]).is_none());
    }

    #[test]
    fn every_sample_is_its_own_cdr_message() {
        for t in layouts() {
            assert!(
                cdr_is_c_layout(t.name),
                "{}: CDR puts a field elsewhere",
                t.name
            );
        }
    }

    #[test]
    fn a_ros2_definition_lists_every_field_and_its_nested_types_once() {
        let text = ros2msg("StateEstimate").expect("a wire type");
        assert!(text.starts_with("qv_msgs/Header header\n"), "{text}");
        assert!(
            text.contains("\nfloat64[12] foot_position_body_m\n"),
            "{text}"
        );
        assert!(text.contains("\nuint8[4] contact\n"), "{text}");
        assert_eq!(text.matches("MSG: qv_msgs/Header\n").count(), 1);
        assert_eq!(text.matches("MSG: qv_msgs/Provenance\n").count(), 1);
        assert!(text.contains("\nuint32 pad\n"), "{text}");
        assert_eq!(ros2msg("NoSuchType"), None);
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
