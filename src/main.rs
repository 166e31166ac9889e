//! `forcesweep`: parse the command line, run, map errors to exit codes.

fn main() -> std::process::ExitCode {
    forcesweep::cli::main_with(std::env::args_os().collect())
}
