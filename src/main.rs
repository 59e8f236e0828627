fn main() -> std::process::ExitCode {
    ejecta::cli::main()
}
