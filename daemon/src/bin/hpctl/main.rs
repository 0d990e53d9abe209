//! hpctl: the command line of hpreach.
fn main() {}
