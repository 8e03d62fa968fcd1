//! Write the WordPiece vocabulary of the generated instructions:
//! `cargo run -p sali-env --example gen_vocab -- fixtures/vocab.txt`.

fn main() -> anyhow::Result<()> {
    let out = std::env::args().nth(1).unwrap_or_else(|| "fixtures/vocab.txt".to_owned());
    let text = sali_env::language::vocab_txt();
    std::fs::write(&out, &text)?;
    println!("{out}: {} tokens, {} words", text.lines().count(), sali_env::language::vocabulary().len());
    Ok(())
}
