//! Config layering, validation and the shipped files.
