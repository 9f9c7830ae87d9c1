//! Validate MCAP files with the Rust `mcap` crate (an implementation independent of the
//! Python writer/reader) and print one JSON object per file on stdout.
//!
//! Checks: start/end magic, chunk CRCs, data-section CRC, summary-section CRC (all through the
//! crate's linear reader), that every message's channel was declared, and that the per-channel
//! message counts agree between three paths: the linear read, an indexed read through the
//! summary's chunk indexes, and the Statistics record. Exit code 0 when every file passes,
//! 1 when any check fails, 2 on a usage or I/O error.

use std::collections::BTreeMap;
use std::fs;
use std::io::Read;

use mcap::records::Record;
use mcap::sans_io::{LinearReadEvent, LinearReader, LinearReaderOptions};
use mcap::Summary;

struct Report {
    file: String,
    errors: Vec<String>,
    messages: BTreeMap<String, u64>,
    indexed_messages: BTreeMap<String, u64>,
    schemas: BTreeMap<String, String>,
    encodings: BTreeMap<String, String>,
    metadata: Vec<String>,
    chunks: u64,
    stats_messages: Option<u64>,
    stats_chunks: Option<u64>,
    log_time_min_ns: Option<u64>,
    log_time_max_ns: Option<u64>,
}

fn esc(s: &str) -> String {
    let mut out = String::with_capacity(s.len() + 2);
    out.push('"');
    for c in s.chars() {
        match c {
            '"' => out.push_str("\\\""),
            '\\' => out.push_str("\\\\"),
            c if (c as u32) < 0x20 => out.push_str(&format!("\\u{:04x}", c as u32)),
            c => out.push(c),
        }
    }
    out.push('"');
    out
}

fn map_u64(m: &BTreeMap<String, u64>) -> String {
    let items: Vec<String> = m.iter().map(|(k, v)| format!("{}:{}", esc(k), v)).collect();
    format!("{{{}}}", items.join(","))
}

fn map_str(m: &BTreeMap<String, String>) -> String {
    let items: Vec<String> = m.iter().map(|(k, v)| format!("{}:{}", esc(k), esc(v))).collect();
    format!("{{{}}}", items.join(","))
}

fn opt(v: Option<u64>) -> String {
    v.map_or("null".to_string(), |x| x.to_string())
}

impl Report {
    fn to_json(&self) -> String {
        let errs: Vec<String> = self.errors.iter().map(|e| esc(e)).collect();
        let meta: Vec<String> = self.metadata.iter().map(|e| esc(e)).collect();
        format!(
            "{{\"file\":{},\"ok\":{},\"errors\":[{}],\"messages\":{},\"indexed_messages\":{},\
             \"schemas\":{},\"message_encodings\":{},\"metadata\":[{}],\"chunks\":{},\
             \"stats_message_count\":{},\"stats_chunk_count\":{},\"log_time_min_ns\":{},\
             \"log_time_max_ns\":{}}}",
            esc(&self.file),
            self.errors.is_empty(),
            errs.join(","),
            map_u64(&self.messages),
            map_u64(&self.indexed_messages),
            map_str(&self.schemas),
            map_str(&self.encodings),
            meta.join(","),
            self.chunks,
            opt(self.stats_messages),
            opt(self.stats_chunks),
            opt(self.log_time_min_ns),
            opt(self.log_time_max_ns),
        )
    }
}

/// Linear pass: every record in file order, chunks decompressed and CRC-checked.
fn linear_pass(buf: &[u8], rep: &mut Report) -> Result<(), String> {
    let opts = LinearReaderOptions::default()
        .with_validate_chunk_crcs(true)
        .with_prevalidate_chunk_crcs(true)
        .with_validate_data_section_crc(true)
        .with_validate_summary_section_crc(true)
        .with_emit_chunks(false)
        // decompressed chunks may be larger than the file: bound memory, not file size
        .with_record_length_limit(1 << 31);
    let mut reader = LinearReader::new_with_options(opts);
    let mut cursor = std::io::Cursor::new(buf);
    let mut schema_names: BTreeMap<u16, (String, String)> = BTreeMap::new();
    let mut channels: BTreeMap<u16, String> = BTreeMap::new();
    while let Some(event) = reader.next_event() {
        match event.map_err(|e| format!("linear read: {e}"))? {
            LinearReadEvent::ReadRequest(need) => {
                let n = cursor.read(reader.insert(need)).map_err(|e| e.to_string())?;
                reader.notify_read(n);
            }
            LinearReadEvent::Record { opcode, data } => {
                let rec = mcap::parse_record(opcode, data).map_err(|e| format!("record: {e}"))?;
                match rec {
                    Record::Schema { header, .. } => {
                        schema_names.insert(header.id, (header.name.clone(), header.encoding));
                    }
                    Record::Channel(c) => {
                        let (sname, senc) = schema_names
                            .get(&c.schema_id)
                            .cloned()
                            .unwrap_or_default();
                        if c.schema_id != 0 && sname.is_empty() {
                            return Err(format!("channel {} names unknown schema {}", c.topic, c.schema_id));
                        }
                        rep.schemas.insert(c.topic.clone(), format!("{sname} ({senc})"));
                        rep.encodings.insert(c.topic.clone(), c.message_encoding.clone());
                        channels.insert(c.id, c.topic);
                    }
                    Record::Message { header, .. } => {
                        let topic = channels
                            .get(&header.channel_id)
                            .ok_or_else(|| format!("message on undeclared channel {}", header.channel_id))?;
                        *rep.messages.entry(topic.clone()).or_insert(0) += 1;
                        let t = header.log_time;
                        rep.log_time_min_ns = Some(rep.log_time_min_ns.map_or(t, |m| m.min(t)));
                        rep.log_time_max_ns = Some(rep.log_time_max_ns.map_or(t, |m| m.max(t)));
                    }
                    Record::Metadata(m) => rep.metadata.push(m.name),
                    _ => {}
                }
            }
        }
    }
    Ok(())
}

/// Indexed pass: the summary's chunk indexes, each chunk streamed on its own.
fn indexed_pass(buf: &[u8], rep: &mut Report) -> Result<(), String> {
    let summary = Summary::read(buf)
        .map_err(|e| format!("summary: {e}"))?
        .ok_or("no summary section")?;
    rep.chunks = summary.chunk_indexes.len() as u64;
    for idx in &summary.chunk_indexes {
        for msg in summary.stream_chunk(buf, idx).map_err(|e| format!("chunk index: {e}"))? {
            let msg = msg.map_err(|e| format!("indexed chunk at {}: {e}", idx.chunk_start_offset))?;
            *rep.indexed_messages.entry(msg.channel.topic.clone()).or_insert(0) += 1;
        }
    }
    let stats = summary.stats.as_ref().ok_or("no statistics record")?;
    rep.stats_messages = Some(stats.message_count);
    rep.stats_chunks = Some(stats.chunk_count as u64);
    let mut by_topic: BTreeMap<String, u64> = BTreeMap::new();
    for (cid, n) in &stats.channel_message_counts {
        let c = summary.channels.get(cid).ok_or_else(|| format!("statistics name unknown channel {cid}"))?;
        *by_topic.entry(c.topic.clone()).or_insert(0) += n;
    }
    by_topic.retain(|_, n| *n > 0);
    let mut linear = rep.messages.clone();
    linear.retain(|_, n| *n > 0);
    if by_topic != linear {
        rep.errors.push(format!("statistics counts {} != linear counts {}", map_u64(&by_topic), map_u64(&linear)));
    }
    if rep.indexed_messages != linear {
        rep.errors.push(format!("indexed counts {} != linear counts {}",
                                map_u64(&rep.indexed_messages), map_u64(&linear)));
    }
    let total: u64 = linear.values().sum();
    if stats.message_count != total {
        rep.errors.push(format!("statistics message_count {} != {} messages read", stats.message_count, total));
    }
    if stats.chunk_count as u64 != rep.chunks {
        rep.errors.push(format!("statistics chunk_count {} != {} chunk indexes", stats.chunk_count, rep.chunks));
    }
    Ok(())
}

fn check(path: &str) -> Report {
    let mut rep = Report {
        file: path.to_string(),
        errors: Vec::new(),
        messages: BTreeMap::new(),
        indexed_messages: BTreeMap::new(),
        schemas: BTreeMap::new(),
        encodings: BTreeMap::new(),
        metadata: Vec::new(),
        chunks: 0,
        stats_messages: None,
        stats_chunks: None,
        log_time_min_ns: None,
        log_time_max_ns: None,
    };
    match fs::read(path) {
        Err(e) => rep.errors.push(format!("cannot read: {e}")),
        Ok(buf) => {
            if let Err(e) = linear_pass(&buf, &mut rep) {
                rep.errors.push(e);
            }
            if let Err(e) = indexed_pass(&buf, &mut rep) {
                rep.errors.push(e);
            }
        }
    }
    rep
}

fn main() {
    let files: Vec<String> = std::env::args().skip(1).collect();
    if files.is_empty() {
        eprintln!("usage: mcap_rs_check FILE.mcap [FILE.mcap ...]");
        std::process::exit(2);
    }
    let mut ok = true;
    for f in &files {
        let rep = check(f);
        ok &= rep.errors.is_empty();
        println!("{}", rep.to_json());
    }
    std::process::exit(if ok { 0 } else { 1 });
}
