//! `cargo xtask gen-vocab`: write the WordPiece `vocab.txt` of the instruction grammar (every word it can emit).

use std::path::PathBuf;

/// Flags of `gen-vocab`.
#[derive(Debug, Clone, clap::Args)]
pub struct GenVocabArgs {
    /// Where to write it.
    #[arg(long, default_value = "fixtures/vocab.txt")]
    pub out: PathBuf,
}

/// Write the vocabulary (to a temporary file renamed over the old one, so a failure leaves it intact).
pub fn run(args: &GenVocabArgs) -> anyhow::Result<()> {
    let text = sali_env::language::vocab_txt();
    crate::output::write(&args.out, text.as_bytes())?;
    println!(
        "{}: {} tokens, {} grammar words",
        args.out.display(),
        text.lines().count(),
        sali_env::language::vocabulary().len()
    );
    Ok(())
}
