use clap::Parser;

fn main() {
    let cli = crease::cli::Cli::parse();
    if let Err(e) = crease::cli::run(cli) {
        // One line per error, whatever a library put in its message.
        let msg = e.to_string().replace('\n', " ");
        eprintln!("error: {msg}");
        std::process::exit(e.exit_code());
    }
}
