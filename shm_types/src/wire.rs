//! Each wire type's field list, written once ([`wire_type!`]): from it come the type's
//! [`Finite`] check (every float of every field, nested types included) and its
//! [`spec::TypeLayout`](crate::spec::TypeLayout); the pattern that binds every field makes a
//! field added to a type and not to its list a compile error. [`sample!`] adds the header
//! accessors of [`Sample`](crate::Sample).

/// Whether every floating-point value of a wire value is finite (integers always are).
pub trait Finite {
    fn all_finite(&self) -> bool;
}

impl Finite for f64 {
    fn all_finite(&self) -> bool {
        self.is_finite()
    }
}

macro_rules! always_finite {
    ($($t:ty),*) => {
        $(impl Finite for $t {
            fn all_finite(&self) -> bool {
                true
            }
        })*
    };
}
always_finite!(u8, u16, u32, u64, i32, i64);

impl<T: Finite, const N: usize> Finite for [T; N] {
    fn all_finite(&self) -> bool {
        self.iter().all(Finite::all_finite)
    }
}

/// `wire_type!(Type, iceoryx2 type name or None, [every field, in order])`.
macro_rules! wire_type {
    ($t:ident, $type_name:expr, [$($f:ident),* $(,)?]) => {
        impl $crate::wire::Finite for $t {
            fn all_finite(&self) -> bool {
                true $(&& $crate::wire::Finite::all_finite(&self.$f))*
            }
        }

        impl $crate::spec::WireType for $t {
            fn layout() -> $crate::spec::TypeLayout {
                #[allow(dead_code)]
                fn every_field_is_listed(v: $t) {
                    let $t { $($f: _),* } = v;
                }
                $crate::spec::TypeLayout {
                    name: stringify!($t),
                    type_name: $type_name,
                    size: core::mem::size_of::<$t>(),
                    align: core::mem::align_of::<$t>(),
                    doc: $crate::spec::type_doc(stringify!($t)),
                    fields: vec![$($crate::spec::FieldLayout {
                        name: stringify!($f),
                        offset: core::mem::offset_of!($t, $f),
                        size: $crate::spec::size_of_field(|v: &$t| &v.$f),
                        rust_type: $crate::spec::type_of_field(|v: &$t| &v.$f),
                        doc: $crate::spec::field_doc(stringify!($t), stringify!($f)),
                    }),*],
                }
            }
        }
    };
}

/// `sample!(Type)` or `sample!(Type, |s| invariant)`: [`Sample`](crate::Sample) for a wire type
/// with a `header` field, finite when [`Finite`] says so.
macro_rules! sample {
    ($t:ident) => {
        sample!($t, |_: &$t| true);
    };
    ($t:ident, $consistent:expr) => {
        impl $crate::Sample for $t {
            fn header(&self) -> &$crate::Header {
                &self.header
            }
            fn header_mut(&mut self) -> &mut $crate::Header {
                &mut self.header
            }
            fn is_finite(&self) -> bool {
                $crate::wire::Finite::all_finite(self)
            }
            fn is_consistent(&self) -> bool {
                let consistent: fn(&$t) -> bool = $consistent;
                consistent(self)
            }
        }
    };
}
