//! The compression a recording's bytes need, apart from how they are written. Each chunk of an MCAP file is
//! decompressed and compressed again with one `zstd` call — the cheapest way any recorder could compress
//! those bytes (the server's recorder feeds the same stream field by field through `mcap`'s writer) — at the
//! recorder's level and at zstd's fast levels, which `mcap`'s writer cannot set (its level is unsigned).
//! Bytes per second over the bytes per cycle bound the cycles per second a recorder on one core can keep
//! pace with.

use std::path::Path;
use std::time::Instant;

use anyhow::{Context, Result, bail};
use mcap::records::Record;
use serde::Serialize;

use crate::stats::Spread;

/// zstd levels measured after the recorder's own ([`hil_server::ZSTD_LEVEL`]).
const FAST_LEVELS: [i32; 2] = [-1, -5];

/// A recording's chunks compressed again in one call each.
#[derive(Debug, Clone, Serialize)]
pub struct ChunkCompression {
    /// Chunks in the file.
    pub chunks: usize,
    /// Their records' bytes before compression.
    pub uncompressed_bytes: u64,
    /// Their bytes as recorded.
    pub compressed_bytes: u64,
    /// The recorder's level first, then [`FAST_LEVELS`].
    pub levels: Vec<LevelRate>,
}

/// One zstd level over every chunk.
#[derive(Debug, Clone, Serialize)]
pub struct LevelRate {
    /// zstd level (negative: the fast levels).
    pub level: i32,
    /// Uncompressed bytes compressed per second, one call per chunk, over the passes.
    pub bytes_per_s: Spread,
    /// Uncompressed over compressed bytes.
    pub ratio: f64,
}

/// Reads `path`, and compresses its chunks again `repeats` times at each level.
pub fn measure(path: &Path, repeats: usize) -> Result<ChunkCompression> {
    let file = std::fs::read(path).with_context(|| format!("reading {}", path.display()))?;
    let mut chunks = Vec::new();
    let mut compressed_bytes = 0;
    for record in mcap::read::LinearReader::new(&file)? {
        if let Record::Chunk { header, data } = record? {
            if header.compression != "zstd" {
                bail!(
                    "{}: a chunk compressed with {:?}, not zstd",
                    path.display(),
                    header.compression
                );
            }
            compressed_bytes += data.len() as u64;
            let capacity = usize::try_from(header.uncompressed_size)?;
            chunks.push(zstd::bulk::decompress(&data, capacity)?);
        }
    }
    if chunks.is_empty() {
        bail!("{}: no chunks to compress", path.display());
    }
    let uncompressed_bytes: u64 = chunks.iter().map(|c| c.len() as u64).sum();
    let recorder_level = i32::try_from(hil_server::ZSTD_LEVEL)?;
    let levels = std::iter::once(recorder_level)
        .chain(FAST_LEVELS)
        .map(|level| compress_all(&chunks, level, repeats))
        .collect::<Result<_>>()?;
    Ok(ChunkCompression {
        chunks: chunks.len(),
        uncompressed_bytes,
        compressed_bytes,
        levels,
    })
}

/// Compresses every chunk at `level`, `repeats` times.
fn compress_all(chunks: &[Vec<u8>], level: i32, repeats: usize) -> Result<LevelRate> {
    let uncompressed: usize = chunks.iter().map(Vec::len).sum();
    let mut compressor = zstd::bulk::Compressor::new(level)?;
    let mut rates = Vec::with_capacity(repeats);
    let mut compressed = 0;
    for _ in 0..repeats {
        let start = Instant::now();
        compressed = 0;
        for chunk in chunks {
            compressed += std::hint::black_box(compressor.compress(chunk)?).len();
        }
        rates.push(uncompressed as f64 / start.elapsed().as_secs_f64());
    }
    Ok(LevelRate {
        level,
        bytes_per_s: Spread::of(&rates),
        ratio: uncompressed as f64 / compressed.max(1) as f64,
    })
}

#[cfg(test)]
mod tests {
    use std::collections::BTreeMap;
    use std::io::BufWriter;

    use super::*;

    /// Writes `messages` copies of a JSON record to an MCAP file with zstd chunks of `chunk_bytes`.
    fn recording(path: &Path, chunk_bytes: Option<u64>, messages: u32) {
        let file = BufWriter::new(std::fs::File::create(path).unwrap());
        let options = mcap::WriteOptions::new()
            .compression(Some(mcap::Compression::Zstd))
            .chunk_size(chunk_bytes)
            .use_chunks(chunk_bytes.is_some());
        let mut writer = options.create(file).unwrap();
        let channel = writer
            .add_channel(0, "/truth", "json", &BTreeMap::new())
            .unwrap();
        for sequence in 0..messages {
            let data = format!(r#"{{"sequence": {sequence}, "altitude_m": 1.5}}"#);
            let header = mcap::records::MessageHeader {
                channel_id: channel,
                sequence,
                log_time: u64::from(sequence),
                publish_time: u64::from(sequence),
            };
            writer
                .write_to_known_channel(&header, data.as_bytes())
                .unwrap();
        }
        writer.finish().unwrap();
    }

    #[test]
    fn every_chunk_is_measured_at_each_level() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("run.mcap");
        recording(&path, Some(4_096), 2_000);
        let measured = measure(&path, 2).unwrap();
        assert!(measured.chunks > 1, "{measured:?}");
        // Each message record: 31 bytes of header and its JSON.
        assert!(measured.uncompressed_bytes > 2_000 * 31, "{measured:?}");
        assert!(
            measured.compressed_bytes < measured.uncompressed_bytes,
            "{measured:?}"
        );
        let levels: Vec<i32> = measured.levels.iter().map(|l| l.level).collect();
        assert_eq!(levels, [1, -1, -5]);
        for level in &measured.levels {
            assert_eq!(level.bytes_per_s.n, 2);
            assert!(level.ratio > 1.0, "{level:?}");
        }
    }

    #[test]
    fn a_recording_without_chunks_is_named_in_the_error() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("unchunked.mcap");
        recording(&path, None, 10);
        let err = measure(&path, 1).unwrap_err().to_string();
        assert!(err.contains("unchunked.mcap: no chunks"), "{err}");
    }
}
