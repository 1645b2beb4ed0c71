use clap::Parser;

fn main() {
    let cli = standup::cli::Cli::parse();
    if let Err(e) = standup::cli::run(cli) {
        eprintln!("standup: {e}");
        std::process::exit(e.exit_code());
    }
}
