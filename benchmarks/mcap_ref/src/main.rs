//! Reference timings for the store benchmark: the Rust `mcap` crate (with prost for protobuf)
//! reading and writing the same tacticli session file.
//!
//!     mcap_ref read  SESSION.mcap REPEAT        -> JSON: median seconds to read, check CRCs,
//!                                                  decompress and decode every frame
//!     mcap_ref write SESSION.mcap OUT.mcap REPEAT -> JSON: median seconds to encode and write
//!                                                  the same messages (zstd, 256 KiB chunks, CRCs)
//!
//! Each prints the median wall time (`seconds`) and the median CPU time of the process, every
//! thread included (`cpu_seconds`, from getrusage): on a shared machine the CPU time is the
//! figure to compare, and it counts the crate's multi-threaded zstd workers too.
use std::{borrow::Cow, collections::BTreeMap, env, fs, io::BufWriter, sync::Arc, time::Instant};

use prost::Message as _;

#[derive(Clone, PartialEq, prost::Message)]
struct BioTacFrame {
    #[prost(string, tag = "1")]
    trial_id: String,
    #[prost(uint64, tag = "2")]
    device_time_us: u64,
    #[prost(uint32, tag = "3")]
    finger: u32,
    #[prost(uint32, repeated, tag = "4")]
    electrodes: Vec<u32>,
    #[prost(uint32, tag = "5")]
    pdc: u32,
    #[prost(uint32, tag = "6")]
    tac: u32,
    #[prost(uint32, tag = "7")]
    tdc: u32,
    #[prost(uint32, repeated, tag = "8")]
    pac: Vec<u32>,
}

#[derive(Clone, PartialEq, prost::Message)]
struct CySkinFrame {
    #[prost(string, tag = "1")]
    trial_id: String,
    #[prost(uint64, tag = "2")]
    device_time_us: u64,
    #[prost(uint32, tag = "3")]
    module: u32,
    #[prost(sint32, repeated, tag = "4")]
    taxels: Vec<i32>,
}

#[derive(Clone, PartialEq, prost::Message)]
struct Displacement {
    #[prost(string, tag = "1")]
    trial_id: String,
    #[prost(uint64, tag = "2")]
    device_time_us: u64,
    #[prost(double, repeated, tag = "3")]
    values: Vec<f64>,
    #[prost(string, tag = "4")]
    unit: String,
    #[prost(double, repeated, tag = "5")]
    effort: Vec<f64>,
}

enum Frame {
    Bio(BioTacFrame),
    Sky(CySkinFrame),
    Disp(Displacement),
    Raw(Vec<u8>),
}

struct Msg {
    channel: Arc<mcap::Channel<'static>>,
    sequence: u32,
    log_time: u64,
    publish_time: u64,
    frame: Frame,
}

fn decode_frame(schema: &str, data: &[u8]) -> Frame {
    match schema {
        "tacticli.BioTacFrame" => Frame::Bio(BioTacFrame::decode(data).unwrap()),
        "tacticli.CySkinFrame" => Frame::Sky(CySkinFrame::decode(data).unwrap()),
        "tacticli.Displacement" => Frame::Disp(Displacement::decode(data).unwrap()),
        _ => Frame::Raw(data.to_vec()),
    }
}

fn schema_of<'a>(ch: &'a mcap::Channel) -> &'a str {
    ch.schema.as_ref().map(|s| s.name.as_str()).unwrap_or("")
}

/// Read every message (chunk CRCs checked), decode every frame; returns (messages, a checksum).
fn read(buf: &[u8]) -> (usize, u64) {
    let (mut n, mut sum) = (0usize, 0u64);
    for m in mcap::MessageStream::new(buf).expect("mcap") {
        let m = m.expect("message");
        n += 1;
        sum += match decode_frame(schema_of(&m.channel), &m.data) {
            Frame::Bio(f) => f.electrodes.len() as u64 + f.pac.len() as u64 + f.pdc as u64,
            Frame::Sky(f) => f.taxels.len() as u64,
            Frame::Disp(f) => f.values.len() as u64,
            Frame::Raw(b) => b.len() as u64,
        };
    }
    (n, sum)
}

/// Every message decoded into its frame, channels shared (the input of a write).
fn load(buf: &[u8]) -> Vec<Msg> {
    let mut channels: BTreeMap<u16, Arc<mcap::Channel<'static>>> = BTreeMap::new();
    let mut out = Vec::new();
    for m in mcap::MessageStream::new(buf).expect("mcap") {
        let m = m.expect("message");
        let ch = &m.channel;
        let channel = channels
            .entry(ch.id)
            .or_insert_with(|| {
                Arc::new(mcap::Channel {
                    id: ch.id,
                    topic: ch.topic.clone(),
                    schema: ch.schema.as_ref().map(|s| {
                        Arc::new(mcap::Schema {
                            id: s.id,
                            name: s.name.clone(),
                            encoding: s.encoding.clone(),
                            data: Cow::Owned(s.data.to_vec()),
                        })
                    }),
                    message_encoding: ch.message_encoding.clone(),
                    metadata: ch.metadata.clone(),
                })
            })
            .clone();
        out.push(Msg {
            frame: decode_frame(schema_of(&m.channel), &m.data),
            channel,
            sequence: m.sequence,
            log_time: m.log_time,
            publish_time: m.publish_time,
        });
    }
    out
}

fn write(msgs: &[Msg], out: &str) {
    let f = BufWriter::new(fs::File::create(out).unwrap());
    let mut w = mcap::WriteOptions::new()
        .compression(Some(mcap::Compression::Zstd))
        .chunk_size(Some(256 * 1024))
        .profile("tacticli")
        .create(f)
        .unwrap();
    let mut ids: BTreeMap<u16, u16> = BTreeMap::new();
    let mut schemas: BTreeMap<String, u16> = BTreeMap::new();
    let mut data = Vec::with_capacity(256);
    for m in msgs {
        let cid = match ids.get(&m.channel.id) {
            Some(c) => *c,
            None => {
                let sid = match &m.channel.schema {
                    Some(s) => *schemas.entry(s.name.clone()).or_insert_with(|| {
                        w.add_schema(&s.name, &s.encoding, &s.data).unwrap()
                    }),
                    None => 0,
                };
                let c = w
                    .add_channel(sid, &m.channel.topic, &m.channel.message_encoding, &BTreeMap::new())
                    .unwrap();
                ids.insert(m.channel.id, c);
                c
            }
        };
        data.clear();
        match &m.frame {
            Frame::Bio(f) => f.encode(&mut data).unwrap(),
            Frame::Sky(f) => f.encode(&mut data).unwrap(),
            Frame::Disp(f) => f.encode(&mut data).unwrap(),
            Frame::Raw(b) => data.extend_from_slice(b),
        }
        let header = mcap::records::MessageHeader {
            channel_id: cid,
            sequence: m.sequence,
            log_time: m.log_time,
            publish_time: m.publish_time,
        };
        w.write_to_known_channel(&header, &data).unwrap();
    }
    w.finish().unwrap();
}

/// User + system CPU seconds of this process so far (all threads).
fn cpu() -> f64 {
    let mut u: libc::rusage = unsafe { std::mem::zeroed() };
    unsafe { libc::getrusage(libc::RUSAGE_SELF, &mut u) };
    let s = |t: libc::timeval| t.tv_sec as f64 + t.tv_usec as f64 * 1e-6;
    s(u.ru_utime) + s(u.ru_stime)
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(|a, b| a.partial_cmp(b).unwrap());
    v[v.len() / 2]
}

fn main() {
    let args: Vec<String> = env::args().collect();
    let usage = "usage: mcap_ref read FILE REPEAT | mcap_ref write FILE OUT REPEAT";
    let mode = args.get(1).expect(usage).as_str();
    let file = fs::File::open(args.get(2).expect(usage)).unwrap();
    let mmap = unsafe { memmap2::Mmap::map(&file) }.unwrap();
    match mode {
        "read" => {
            let repeat: usize = args.get(3).map(|s| s.parse().unwrap()).unwrap_or(5);
            let (mut times, mut cpus) = (Vec::new(), Vec::new());
            let (mut n, mut sum) = (0, 0);
            for _ in 0..repeat {
                let (t, c) = (Instant::now(), cpu());
                (n, sum) = read(&mmap);
                times.push(t.elapsed().as_secs_f64());
                cpus.push(cpu() - c);
            }
            println!(
                "{{\"messages\": {}, \"checksum\": {}, \"seconds\": {}, \"cpu_seconds\": {}}}",
                n,
                sum,
                median(times),
                median(cpus)
            );
        }
        "write" => {
            let out = args.get(3).expect(usage);
            let repeat: usize = args.get(4).map(|s| s.parse().unwrap()).unwrap_or(5);
            let msgs = load(&mmap);
            let (mut times, mut cpus) = (Vec::new(), Vec::new());
            for _ in 0..repeat {
                let (t, c) = (Instant::now(), cpu());
                write(&msgs, out);
                times.push(t.elapsed().as_secs_f64());
                cpus.push(cpu() - c);
            }
            println!(
                "{{\"messages\": {}, \"seconds\": {}, \"cpu_seconds\": {}}}",
                msgs.len(),
                median(times),
                median(cpus)
            );
        }
        _ => panic!("{}", usage),
    }
}
