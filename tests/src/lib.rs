//! Cross-crate tests live in `tests/`; this library is empty on purpose
//! (a package needs a target).
