//! Seed corpora and the deterministic input of each execution.
//!
//! A corpus directory holds the seed files of one target (`fuzz/corpus/<target>/`). A
//! multi-part target (the `map_server` map: YAML + PGM) groups its seed files by file stem.
//! Files in a `support/` subdirectory are not seeds: the worker copies them into its scratch
//! directory once, so that seeds can refer to them (a world TOML naming a map file).

use super::mutate;
use super::targets::Target;
use anyhow::{Context, Result, bail};
use rand::SeedableRng;
use rand_pcg::Pcg64Mcg;
use std::collections::BTreeSet;
use std::path::{Path, PathBuf};

/// One input: the bytes of each part of the target, in [`Target::parts`] order.
pub type Input = Vec<Vec<u8>>;

/// Tokens taken from the seeds of one part, for dictionary mutations.
#[derive(Debug, Default, Clone)]
pub struct Dictionary {
    /// Printable runs (3..=40 bytes): words, topic names, type names.
    pub words: Vec<Vec<u8>>,
    /// Keys of `key = value`, `key: value` and `"key":` entries.
    pub keys: Vec<Vec<u8>>,
}

/// The seeds of a target, with what the mutator draws on.
#[derive(Debug)]
pub struct Corpus {
    pub target: Target,
    /// Where the seeds came from (a directory, or `<built-in>`).
    pub origin: String,
    /// Seed names, for the summary (one per seed).
    pub names: Vec<String>,
    /// Seed inputs.
    pub seeds: Vec<Input>,
    /// One dictionary per part.
    pub dicts: Vec<Dictionary>,
    /// Support files copied into the scratch directory: (file name, bytes).
    pub support: Vec<(String, Vec<u8>)>,
    /// Longest input the mutator may produce, bytes.
    pub max_len: usize,
}

/// The corpus directory used when none is given: `fuzz/corpus/<target>` under the current
/// directory, else under the source tree the binary was built from.
pub fn default_dir(target: Target) -> Result<PathBuf> {
    let rel = Path::new("fuzz").join("corpus").join(target.name());
    let candidates = [
        rel.clone(),
        Path::new(env!("CARGO_MANIFEST_DIR")).join(&rel),
    ];
    for c in &candidates {
        if c.is_dir() {
            return Ok(c.clone());
        }
    }
    bail!(
        "no seed corpus for target `{}`: looked for {} and {}; run from the enmbench source \
         tree or pass --corpus DIR",
        target.name(),
        candidates[0].display(),
        candidates[1].display()
    )
}

impl Corpus {
    /// Loads the seeds of `target` from `dir` (or its built-in seeds when `dir` is `None`
    /// and it has some). `scratch` is a directory for temporary files (the MCAP target adds
    /// an uncompressed rewrite of each seed bag there, so mutations reach the CDR decoder).
    pub fn load(target: Target, dir: Option<&Path>, scratch: &Path) -> Result<Corpus> {
        let (origin, mut names, mut seeds, support) = match (dir, target.builtin_seeds()) {
            (None, Some(builtin)) => {
                let names = (0..builtin.len()).map(|i| format!("builtin-{i}")).collect();
                let seeds = builtin.into_iter().map(|s| vec![s]).collect();
                ("<built-in>".to_string(), names, seeds, Vec::new())
            }
            (dir, _) => {
                let dir = match dir {
                    Some(d) => d.to_path_buf(),
                    None => default_dir(target)?,
                };
                let (names, seeds) = read_seed_files(target, &dir)?;
                let support = read_support(&dir)?;
                (dir.display().to_string(), names, seeds, support)
            }
        };
        if target == Target::Mcap {
            let mut extra = Vec::new();
            for (name, s) in names.iter().zip(&seeds) {
                if let Some(u) = uncompressed_copy(&s[0], scratch)
                    .with_context(|| format!("rewriting seed {name} uncompressed"))?
                {
                    extra.push((format!("{name} (uncompressed rewrite)"), vec![u]));
                }
            }
            for (n, s) in extra {
                names.push(n);
                seeds.push(s);
            }
        }
        if seeds.is_empty() {
            bail!(
                "the seed corpus {origin} holds no seed for target `{}` (expected files ending \
                 in {})",
                target.name(),
                target
                    .parts()
                    .iter()
                    .flat_map(|p| p.extensions.iter().map(|e| format!(".{e}")))
                    .collect::<Vec<_>>()
                    .join(" / ")
            );
        }
        let dicts = (0..target.parts().len())
            .map(|p| dictionary(seeds.iter().map(|s| s[p].as_slice())))
            .collect();
        let longest = seeds
            .iter()
            .map(|s| s.iter().map(Vec::len).max().unwrap_or(0))
            .max()
            .unwrap_or(0);
        Ok(Corpus {
            target,
            origin,
            names,
            seeds,
            dicts,
            support,
            max_len: longest * 2 + 256 * 1024,
        })
    }

    /// The input of execution `index`: seed `index` itself for the first executions, then a
    /// mutated seed. A pure function of (`seed`, `index`) and the corpus.
    pub fn input(&self, seed: u64, index: u64) -> Input {
        if let Some(s) = usize::try_from(index).ok().and_then(|i| self.seeds.get(i)) {
            return s.clone();
        }
        let mut rng = Pcg64Mcg::seed_from_u64(splitmix64(seed ^ splitmix64(index)));
        mutate::mutate_input(self, &mut rng)
    }

    /// Writes the support files into `dir`.
    pub fn install_support(&self, dir: &Path) -> Result<()> {
        for (name, bytes) in &self.support {
            let p = dir.join(name);
            std::fs::write(&p, bytes).with_context(|| format!("writing {}", p.display()))?;
        }
        Ok(())
    }

    /// Serializes an input for a file: the bytes themselves for a one-part target, else the
    /// container format of [`decode_input`].
    pub fn encode_input(&self, input: &Input) -> Vec<u8> {
        encode_parts(self.target, input)
    }
}

/// SplitMix64 finalizer: spreads (seed, index) over the RNG seed space.
fn splitmix64(x: u64) -> u64 {
    let mut z = x.wrapping_add(0x9e37_79b9_7f4a_7c15);
    z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
    z ^ (z >> 31)
}

const CONTAINER_MAGIC: &[u8] = b"ENMBENCH-FUZZ-PARTS 1\n";

/// Multi-part inputs are saved as `ENMBENCH-FUZZ-PARTS 1\n`, then per part a line
/// `<file name> <length>\n`, the bytes and a `\n`.
pub fn encode_parts(target: Target, input: &Input) -> Vec<u8> {
    if input.len() == 1 {
        return input[0].clone();
    }
    let mut out = CONTAINER_MAGIC.to_vec();
    for (spec, data) in target.parts().iter().zip(input) {
        out.extend_from_slice(format!("{} {}\n", spec.file_name, data.len()).as_bytes());
        out.extend_from_slice(data);
        out.push(b'\n');
    }
    out
}

/// Reads an input saved by [`encode_parts`] (the raw file for a one-part target).
pub fn decode_input(target: Target, bytes: &[u8], file: &Path) -> Result<Input> {
    let parts = target.parts();
    if parts.len() == 1 {
        return Ok(vec![bytes.to_vec()]);
    }
    let bad = |why: String| {
        anyhow::anyhow!(
            "{} is not a saved `{}` fuzz input: {why} (multi-part inputs start with {:?})",
            file.display(),
            target.name(),
            String::from_utf8_lossy(CONTAINER_MAGIC).trim_end()
        )
    };
    let mut rest = bytes
        .strip_prefix(CONTAINER_MAGIC)
        .ok_or_else(|| bad("no container header".into()))?;
    let mut out = Vec::new();
    for spec in parts {
        let nl = rest
            .iter()
            .position(|&b| b == b'\n')
            .ok_or_else(|| bad(format!("no header line for part {}", spec.file_name)))?;
        let line = String::from_utf8_lossy(&rest[..nl]).into_owned();
        let (name, len) = line
            .rsplit_once(' ')
            .ok_or_else(|| bad(format!("bad part header `{line}`")))?;
        if name != spec.file_name {
            return Err(bad(format!(
                "expected part {}, found {name}",
                spec.file_name
            )));
        }
        let len: usize = len
            .parse()
            .map_err(|_| bad(format!("bad part length in `{line}`")))?;
        rest = &rest[nl + 1..];
        if rest.len() < len + 1 {
            return Err(bad(format!("part {name} is cut short")));
        }
        out.push(rest[..len].to_vec());
        rest = &rest[len + 1..];
    }
    Ok(out)
}

fn read_seed_files(target: Target, dir: &Path) -> Result<(Vec<String>, Vec<Input>)> {
    let parts = target.parts();
    let entries = std::fs::read_dir(dir)
        .with_context(|| format!("reading the seed corpus directory {}", dir.display()))?;
    let mut files: Vec<PathBuf> = entries
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.is_file())
        .filter(|p| {
            let n = p.file_name().and_then(|n| n.to_str()).unwrap_or("");
            !n.starts_with('.') && !n.to_ascii_lowercase().starts_with("readme")
        })
        .collect();
    files.sort();
    let ext_of = |p: &Path| {
        p.extension()
            .and_then(|e| e.to_str())
            .unwrap_or("")
            .to_ascii_lowercase()
    };
    let part_of = |p: &Path| {
        let e = ext_of(p);
        parts
            .iter()
            .position(|s| s.extensions.is_empty() || s.extensions.contains(&e.as_str()))
    };
    let read = |p: &Path| std::fs::read(p).with_context(|| format!("reading seed {}", p.display()));
    let mut names = Vec::new();
    let mut seeds = Vec::new();
    if parts.len() == 1 {
        for f in files.iter().filter(|f| part_of(f).is_some()) {
            names.push(file_name(f));
            seeds.push(vec![read(f)?]);
        }
        return Ok((names, seeds));
    }
    // group by stem
    let stems: BTreeSet<String> = files
        .iter()
        .filter(|f| part_of(f).is_some())
        .filter_map(|f| f.file_stem().and_then(|s| s.to_str()).map(str::to_string))
        .collect();
    for stem in stems {
        let mut input = Vec::new();
        for (k, spec) in parts.iter().enumerate() {
            let found: Vec<&PathBuf> = files
                .iter()
                .filter(|f| f.file_stem().and_then(|s| s.to_str()) == Some(stem.as_str()))
                .filter(|f| part_of(f) == Some(k))
                .collect();
            match found.as_slice() {
                [one] => input.push(read(one)?),
                [] => bail!(
                    "seed `{stem}` in {} has no {} part (a file {stem}.{}); each seed of target \
                     `{}` needs one file per part",
                    dir.display(),
                    spec.file_name,
                    spec.extensions[0],
                    target.name()
                ),
                _ => bail!(
                    "seed `{stem}` in {} has several {} files; keep one",
                    dir.display(),
                    spec.file_name
                ),
            }
        }
        names.push(stem);
        seeds.push(input);
    }
    Ok((names, seeds))
}

fn read_support(dir: &Path) -> Result<Vec<(String, Vec<u8>)>> {
    let sup = dir.join("support");
    if !sup.is_dir() {
        return Ok(Vec::new());
    }
    let mut files: Vec<PathBuf> = std::fs::read_dir(&sup)
        .with_context(|| format!("reading {}", sup.display()))?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.is_file())
        .collect();
    files.sort();
    files
        .iter()
        .map(|f| {
            let bytes = std::fs::read(f).with_context(|| format!("reading {}", f.display()))?;
            Ok((file_name(f), bytes))
        })
        .collect()
}

fn file_name(p: &Path) -> String {
    p.file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default()
}

/// Tokens of the seeds of one part.
fn dictionary<'a>(seeds: impl Iterator<Item = &'a [u8]>) -> Dictionary {
    let mut words = BTreeSet::new();
    let mut keys = BTreeSet::new();
    for s in seeds {
        let mut run = 0usize;
        for (i, &b) in s.iter().chain(std::iter::once(&0u8)).enumerate() {
            if (0x21..0x7f).contains(&b) {
                run += 1;
            } else {
                if (3..=40).contains(&run) {
                    words.insert(s[i - run..i].to_vec());
                }
                run = 0;
            }
        }
        for span in mutate::key_spans(s) {
            keys.insert(s[span].to_vec());
        }
    }
    let thin = |set: BTreeSet<Vec<u8>>| -> Vec<Vec<u8>> {
        // keep at most 2048, spread over the sorted set
        let v: Vec<Vec<u8>> = set.into_iter().collect();
        let step = v.len().div_ceil(2048).max(1);
        v.into_iter().step_by(step).collect()
    };
    Dictionary {
        words: thin(words),
        keys: thin(keys),
    }
}

/// An uncompressed, small-chunk rewrite of a seed bag (None if the bag cannot be read).
fn uncompressed_copy(bytes: &[u8], scratch: &Path) -> Result<Option<Vec<u8>>> {
    use logio::{BagCompression, BagOptions, BagReader, BagWriter};
    let src = scratch.join("seed-rewrite-in.mcap");
    let dst = scratch.join("seed-rewrite-out.mcap");
    std::fs::write(&src, bytes).with_context(|| format!("writing {}", src.display()))?;
    let Ok(bag) = BagReader::open(&src) else {
        return Ok(None);
    };
    let opts = BagOptions {
        compression: BagCompression::None,
        chunk_size: 32 * 1024,
    };
    let mut w = BagWriter::create_with(&dst, opts)?;
    for m in bag.messages()? {
        w.write_raw(&m?)?;
    }
    w.finish()?;
    let out = std::fs::read(&dst).with_context(|| format!("reading {}", dst.display()))?;
    let _ = std::fs::remove_file(&src);
    let _ = std::fs::remove_file(&dst);
    Ok(Some(out))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn tum_corpus(scratch: &Path) -> Corpus {
        let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("fuzz/corpus/tum");
        Corpus::load(Target::Tum, Some(&dir), scratch).expect("tum corpus")
    }

    #[test]
    fn inputs_depend_only_on_the_seed_and_the_index() {
        let scratch = tempfile::tempdir().expect("temp dir");
        let (a, b) = (tum_corpus(scratch.path()), tum_corpus(scratch.path()));
        let n = a.seeds.len() as u64;
        assert_eq!(
            a.input(7, 0),
            a.seeds[0],
            "execution 0 runs seed 0 unchanged"
        );
        let (mut differ, mut mutated) = (0, 0);
        for i in n..n + 200 {
            let x = a.input(7, i);
            assert_eq!(x, b.input(7, i), "execution {i}");
            assert_eq!(x, a.input(7, i), "execution {i} again");
            if x != a.input(8, i) {
                differ += 1;
            }
            if a.seeds.iter().all(|s| *s != x) {
                mutated += 1;
            }
        }
        assert!(
            differ > 150,
            "seeds 7 and 8 gave {differ} of 200 different inputs"
        );
        assert!(
            mutated > 150,
            "only {mutated} of 200 inputs differ from every seed"
        );
    }

    #[test]
    fn multi_part_inputs_survive_the_container_format() {
        let input: Input = vec![
            b"image: map.pgm\n".to_vec(),
            b"P5\n1 1\n255\n\n\x00".to_vec(),
        ];
        let bytes = encode_parts(Target::Map, &input);
        let back = decode_input(Target::Map, &bytes, Path::new("x.bin")).expect("decodes");
        assert_eq!(back, input);
        let err = decode_input(Target::Map, &bytes[..bytes.len() - 3], Path::new("x.bin"))
            .expect_err("cut short");
        assert!(err.to_string().contains("cut short"), "{err}");
    }
}
