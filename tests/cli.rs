//! The real `rally` binary in a temp directory.
