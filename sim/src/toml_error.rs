//! File-and-line positions for errors in TOML (or any text) files, shared
//! by the world loader and the scenario parser.

/// 1-based line of byte offset `pos` in `text` (offsets past the end count
/// as the end).
pub fn line_of(text: &str, pos: usize) -> usize {
    text.as_bytes()[..pos.min(text.len())]
        .iter()
        .filter(|&&b| b == b'\n')
        .count()
        + 1
}

/// 1-based column (in characters) of byte offset `pos` in `text`.
pub fn column_of(text: &str, pos: usize) -> usize {
    let pos = pos.min(text.len());
    let start = text[..pos].rfind('\n').map_or(0, |i| i + 1);
    text[start..pos].chars().count() + 1
}
