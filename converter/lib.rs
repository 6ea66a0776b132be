//! The rigmo converter: readers → solver → writers, with a plain intermediate
//! representation between them. The [`convert`] driver does no I/O of its own.

// `!(x > 0.0)` is how the readers reject NaN together with the values out of range.
#![allow(clippy::neg_cmp_op_on_partial_ord)]

pub mod driver;
pub mod error;
pub mod ir;
pub mod readers;
pub mod report;
pub mod settings;
pub mod writers;

pub use driver::{convert, convert_with, ConvertOptions, Converted, NetworkStart};
pub use error::{exit_code, ConvertError};
pub use ir::{AnimatedMesh, SourceInfo};
pub use settings::Settings;
