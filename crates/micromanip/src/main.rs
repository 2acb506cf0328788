//! The `micromanip` command: see `micromanip --help`.

use std::process::ExitCode;

fn main() -> ExitCode {
    micromanip::run(std::env::args_os())
}
