//! The macros that define the wire types and codes once: each emits the Rust item and its entry
//! in the [`contract`](crate::contract), whose descriptions are the items' doc comments.

/// A `#[repr(C)]` zero-copy payload type and its contract [`Layout`](crate::contract::Layout).
macro_rules! wire_struct {
    (
        $(#[doc = $doc:literal])*
        #[type_name($tn:tt)]
        pub struct $name:ident {
            $(
                $(#[doc = $fdoc:literal])*
                pub $field:ident : $fty:ty,
            )*
        }
    ) => {
        $(#[doc = $doc])*
        #[repr(C)]
        #[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
        #[type_name($tn)]
        pub struct $name {
            $(
                $(#[doc = $fdoc])*
                pub $field: $fty,
            )*
        }

        impl $crate::contract::WireType for $name {
            fn wire_type() -> String {
                stringify!($name).to_string()
            }
        }

        impl $name {
            /// The iceoryx2 type name, the same in every language.
            pub const TYPE_NAME: &'static str = $tn;

            /// Size, alignment, and every field's offset, size, type and meaning.
            pub fn layout() -> $crate::contract::Layout {
                $crate::contract::Layout {
                    name: stringify!($name),
                    type_name: $tn,
                    size: core::mem::size_of::<$name>(),
                    align: core::mem::align_of::<$name>(),
                    doc: $crate::contract::doc_text(&[$($doc),*]),
                    fields: vec![$(
                        $crate::contract::Field {
                            name: stringify!($field),
                            offset: core::mem::offset_of!($name, $field),
                            size: core::mem::size_of::<$fty>(),
                            ty: <$fty as $crate::contract::WireType>::wire_type(),
                            doc: $crate::contract::doc_text(&[$($fdoc),*]),
                        }
                    ),*],
                }
            }
        }
    };
}

/// A module of `u32` wire codes and a `codes()` listing them for the contract.
macro_rules! wire_codes {
    (
        $(#[doc = $doc:literal])*
        pub mod $module:ident {
            $(
                $(#[doc = $cdoc:literal])*
                $code:ident = $value:literal,
            )*
        }
    ) => {
        $(#[doc = $doc])*
        pub mod $module {
            $(
                $(#[doc = $cdoc])*
                pub const $code: u32 = $value;
            )*

            /// Every code of this set, for the contract.
            pub fn codes() -> Vec<$crate::contract::Code> {
                vec![$(
                    $crate::contract::Code {
                        name: stringify!($code).to_lowercase(),
                        value: $value,
                        meaning: $crate::contract::doc_text(&[$($cdoc),*]),
                        message: None,
                    }
                ),*]
            }
        }
    };
}

/// The response status enum, with its short messages and contract codes.
macro_rules! wire_status {
    (
        $(#[doc = $doc:literal])*
        pub enum $name:ident {
            $(
                $(#[doc = $vdoc:literal])*
                $variant:ident = $value:literal => $message:literal,
            )*
        }
    ) => {
        $(#[doc = $doc])*
        #[repr(u32)]
        #[derive(Debug, Clone, Copy, PartialEq, Eq)]
        pub enum $name {
            $(
                $(#[doc = $vdoc])*
                $variant = $value,
            )*
        }

        impl $name {
            /// Every status, in code order.
            pub const ALL: &'static [$name] = &[$($name::$variant),*];

            /// The status of a wire code (unknown codes are [`Status::Internal`]).
            pub fn from_code(code: u32) -> $name {
                match code {
                    $($value => $name::$variant,)*
                    _ => $name::Internal,
                }
            }

            /// A short description for error messages.
            pub fn describe(self) -> &'static str {
                match self {
                    $($name::$variant => $message,)*
                }
            }

            /// Every status code, for the contract.
            pub fn codes() -> Vec<$crate::contract::Code> {
                vec![$(
                    $crate::contract::Code {
                        name: $crate::contract::snake_case(stringify!($variant)),
                        value: $value,
                        meaning: $crate::contract::doc_text(&[$($vdoc),*]),
                        message: Some($message),
                    }
                ),*]
            }
        }
    };
}

/// Constants with a contract entry each: the constants themselves and a `constants()` listing
/// them (value and doc comment) for the contract.
macro_rules! wire_constants {
    (
        $(
            $(#[doc = $doc:literal])*
            pub const $name:ident : $t:ty = $value:expr;
        )*
    ) => {
        $(
            $(#[doc = $doc])*
            pub const $name: $t = $value;
        )*

        /// Every constant declared beside this function, for the contract.
        pub fn constants() -> Vec<$crate::contract::Constant> {
            vec![$(
                $crate::contract::Constant {
                    name: stringify!($name),
                    value: $name as u64,
                    doc: $crate::contract::doc_text(&[$($doc),*]),
                }
            ),*]
        }
    };
}
