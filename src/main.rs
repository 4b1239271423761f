use clap::Parser;

fn main() {
    let cli = crease::cli::Cli::parse();
    if let Err(e) = crease::cli::run(cli) {
        eprintln!("error: {e}");
        std::process::exit(e.exit_code());
    }
}
