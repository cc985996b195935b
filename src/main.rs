//! The `dustcake` command: a thin shell over the library.

fn main() -> std::process::ExitCode {
    dustcake::cli::main()
}
