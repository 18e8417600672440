//! The `ylgs` binary: parses the command line and runs the chosen command.

fn main() -> std::process::ExitCode {
    ylgs::cli::main()
}
