//! The `ejecta` binary: the command line over the `ejecta` library.

mod cli;

fn main() -> std::process::ExitCode {
    cli::main()
}
