//! `fuzzyloc-hw decode lms|rflex|arduino FILE`: a sniffer for real captures. One JSON object per
//! frame or event on stdout; bad frames are events, not failures (exit 0 once the file was read).

use std::io::Write;
use std::path::PathBuf;

use anyhow::Context;
use fuzzyloc_codecs::arduino;
use fuzzyloc_codecs::rflex::{self, Message, PacketDeframer, PacketEvent};
use fuzzyloc_codecs::sick::protocol::{self as lms, DeframeEvent, Deframer, DeframerConfig, Reply};
use serde_json::{json, Value};

#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum Protocol {
    /// SICK LMS 2xx telegrams (both directions; ACK/NAK bytes are events).
    Lms,
    /// iRobot rFLEX packets.
    Rflex,
    /// ros_arduino_bridge text lines.
    Arduino,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum Format {
    /// Hex text if the file holds only hex digits and whitespace, else raw bytes.
    Auto,
    Hex,
    Raw,
}

#[derive(Debug, clap::Args)]
pub struct DecodeArgs {
    /// Which protocol the capture holds.
    pub protocol: Protocol,
    /// The capture: raw bytes, or hex bytes separated by whitespace (e.g. `02 80 03 00 …`).
    pub file: PathBuf,
    #[arg(long, value_enum, default_value_t = Format::Auto)]
    pub format: Format,
    /// Measuring mode (config block D) for LMS range decoding.
    #[arg(long, default_value_t = 0)]
    pub measuring_mode: u8,
    /// Omit per-beam ranges from scan objects.
    #[arg(long)]
    pub no_ranges: bool,
}

/// Parses whitespace-separated hex bytes; errors name the offending token and its position.
pub fn parse_hex(text: &str) -> anyhow::Result<Vec<u8>> {
    let mut out = Vec::new();
    for (i, tok) in text.split_whitespace().enumerate() {
        let t = tok.trim_start_matches("0x").trim_start_matches("0X");
        if t.is_empty() || t.len() % 2 != 0 {
            anyhow::bail!(
                "hex token {} ({tok:?}) does not have an even number of digits",
                i + 1
            );
        }
        for k in (0..t.len()).step_by(2) {
            let b = u8::from_str_radix(&t[k..k + 2], 16)
                .with_context(|| format!("hex token {} ({tok:?}) is not hexadecimal", i + 1))?;
            out.push(b);
        }
    }
    Ok(out)
}

fn load(args: &DecodeArgs) -> anyhow::Result<Vec<u8>> {
    let bytes = std::fs::read(&args.file)
        .with_context(|| format!("cannot read capture {}", args.file.display()))?;
    let looks_hex = !bytes.is_empty()
        && bytes
            .iter()
            .all(|b| b.is_ascii_hexdigit() || b.is_ascii_whitespace() || *b == b'x');
    let hex = match args.format {
        Format::Hex => true,
        Format::Raw => false,
        // Arduino captures are ASCII text themselves: only treat them as hex if explicitly
        // whitespace-separated pairs.
        Format::Auto => looks_hex && (args.protocol != Protocol::Arduino || bytes.contains(&b' ')),
    };
    if hex {
        let text = std::str::from_utf8(&bytes).context("hex capture is not text")?;
        parse_hex(text).with_context(|| format!("in {}", args.file.display()))
    } else {
        Ok(bytes)
    }
}

pub fn run(args: &DecodeArgs) -> anyhow::Result<()> {
    // The capture is named on the command line: unreadable or bad hex is a usage error.
    let bytes = fuzzyloc_exit::UsageResultExt::usage(load(args))?;
    let stdout = std::io::stdout();
    let mut out = std::io::BufWriter::new(stdout.lock());
    let mut emit = |v: Value| -> anyhow::Result<()> {
        serde_json::to_writer(&mut out, &v)?;
        out.write_all(b"\n")?;
        Ok(())
    };
    match args.protocol {
        Protocol::Lms => decode_lms(&bytes, args, &mut emit)?,
        Protocol::Rflex => decode_rflex(&bytes, &mut emit)?,
        Protocol::Arduino => decode_arduino(&bytes, &mut emit)?,
    }
    Ok(())
}

/// JSON for one LMS frame (either direction).
pub fn lms_frame_json(
    frame: &[u8],
    offset: usize,
    mode: lms::MeasuringMode,
    ranges: bool,
) -> Value {
    if frame[1] == lms::ADDR_TO_LMS {
        return match lms::decode_command(frame) {
            Ok(c) => json!({"offset": offset, "direction": "to_lms", "kind": "command",
                            "code": format!("{:#04x}", c.code()), "command": format!("{c:?}"),
                            "crc": "ok", "len": frame.len()}),
            Err(e) => json!({"offset": offset, "direction": "to_lms", "kind": "bad_command",
                             "error": e.to_string(), "len": frame.len()}),
        };
    }
    let t = match lms::decode_reply(frame) {
        Ok(t) => t,
        Err(e) => {
            return json!({"offset": offset, "kind": "bad_reply", "code": format!("{:#04x}", frame[4]),
                          "error": e.to_string(), "len": frame.len()})
        }
    };
    let mut v = json!({
        "offset": offset, "direction": "from_lms", "kind": t.reply.kind(),
        "code": format!("{:#04x}", t.reply.code()), "crc": "ok", "len": frame.len(),
        "status": t.status.0, "severity": t.status.severity(),
        "pollution": t.status.pollution(), "implausible": t.status.implausible(),
    });
    let m = v.as_object_mut().expect("object");
    let text = |b: &[u8]| String::from_utf8_lossy(b).into_owned();
    match &t.reply {
        Reply::PowerOn { text: s } | Reply::Type { text: s } => {
            m.insert("text".into(), json!(text(s)));
        }
        Reply::ModeSwitch(r) => {
            m.insert("result".into(), json!(format!("{r:?}")));
        }
        Reply::Scan(s) => {
            let mut r = Vec::new();
            let reserved = lms::values_to_ranges_m(&s.values, s.info.units, mode, &mut r);
            m.insert("n_values".into(), json!(s.info.n_values));
            m.insert("units".into(), json!(s.info.units));
            m.insert("partial".into(), json!(s.info.partial));
            m.insert("partial_index".into(), json!(s.info.partial_index));
            m.insert("realtime_index".into(), json!(s.realtime_index));
            m.insert("reserved_values".into(), json!(reserved));
            if ranges {
                m.insert("ranges_m".into(), json!(r));
            }
        }
        Reply::Status(s) => {
            let var = s.variant();
            m.insert("angle_deg".into(), json!(var.angle_deg));
            m.insert("resolution_cdeg".into(), json!(var.resolution_cdeg));
            m.insert("units".into(), json!(s.units()));
            m.insert(
                "operating_mode".into(),
                json!(format!("{:#04x}", s.operating_mode())),
            );
            m.insert("measuring_mode".into(), json!(s.measuring_mode().0));
            m.insert("baud".into(), json!(s.baud().map(|b| b.bits_per_s())));
            m.insert("software".into(), json!(text(s.software_version())));
        }
        Reply::Errors(e) => {
            m.insert("errors".into(), json!(e));
        }
        Reply::Variant { accepted, variant } => {
            m.insert("accepted".into(), json!(accepted));
            m.insert("angle_deg".into(), json!(variant.angle_deg));
            m.insert("resolution_cdeg".into(), json!(variant.resolution_cdeg));
        }
        Reply::Config(c) | Reply::ConfigWritten { config: c, .. } => {
            if let Reply::ConfigWritten { accepted, .. } = &t.reply {
                m.insert("accepted".into(), json!(accepted));
            }
            m.insert("measuring_mode".into(), json!(c.measuring_mode().0));
            m.insert("units_byte".into(), json!(c.units_byte()));
            m.insert("config".into(), json!(c.as_bytes()));
        }
        Reply::NotAcknowledged { data } | Reply::Other { data, .. } => {
            m.insert("data".into(), json!(data));
        }
        Reply::ResetAck => {}
    }
    v
}

fn decode_lms(
    bytes: &[u8],
    args: &DecodeArgs,
    emit: &mut dyn FnMut(Value) -> anyhow::Result<()>,
) -> anyhow::Result<()> {
    // A sniffer sees both directions: accept any address byte.
    let mut d = Deframer::new(DeframerConfig {
        address: None,
        ack_nak_tokens: true,
    });
    d.push(bytes);
    let mode = lms::MeasuringMode(args.measuring_mode);
    let mut frame = Vec::new();
    let mut flushed = false;
    loop {
        let Some(ev) = d.pop(&mut frame) else {
            if flushed {
                break;
            }
            // End of file: whatever is incomplete is truncated.
            d.flush();
            flushed = true;
            continue;
        };
        let consumed = bytes.len() - d.buffered();
        let v = match ev {
            DeframeEvent::Frame { len } => {
                lms_frame_json(&frame, consumed - len, mode, !args.no_ranges)
            }
            DeframeEvent::Ack => json!({"offset": consumed - 1, "kind": "ack"}),
            DeframeEvent::Nak => json!({"offset": consumed - 1, "kind": "nak"}),
            DeframeEvent::Skipped { bytes: n } => {
                json!({"offset": consumed - n, "kind": "skipped", "bytes": n})
            }
            DeframeEvent::BadLength { len } => json!({"offset": consumed - 1, "kind": "resync",
                "reason": format!("LEN {len} outside 1..={}", lms::MAX_LEN)}),
            DeframeEvent::BadCrc {
                len,
                computed,
                received,
            } => json!({"offset": consumed - 1,
                "kind": "resync", "crc": "bad", "len": len,
                "reason": format!("CRC mismatch: computed {computed:#06x}, received {received:#06x}")}),
            DeframeEvent::Truncated { have, need } => json!({"offset": consumed - 1,
                "kind": "resync", "reason": format!("truncated: {have} of {need} bytes")}),
        };
        emit(v)?;
    }
    let s = d.stats();
    emit(
        json!({"kind": "summary", "bytes": bytes.len(), "frames": s.frames, "crc_errors": s.crc_errors,
                "resyncs": s.resyncs, "acks": s.acks, "naks": s.naks, "skipped_bytes": s.skipped_bytes}),
    )
}

fn rflex_json(m: &Message, p: &rflex::Packet) -> Value {
    let base = json!({"kind": "packet", "port": p.port, "id": p.id, "opcode": p.opcode});
    let mut v = base;
    let o = v.as_object_mut().expect("object");
    match m {
        Message::MotSystemReportReq { period, axis_mask } => {
            o.insert("message".into(), json!("mot_system_report_req"));
            o.insert("period".into(), json!(period));
            o.insert("axis_mask".into(), json!(axis_mask));
        }
        Message::MotSystemReport(r) => {
            o.insert("message".into(), json!("mot_system_report"));
            o.insert("report".into(), json!(r));
        }
        Message::MotAxisSetDir {
            axis,
            velocity,
            acceleration,
            torque,
            direction,
        } => {
            o.insert("message".into(), json!("mot_axis_set_dir"));
            o.insert("axis".into(), json!(axis));
            o.insert("velocity".into(), json!(velocity));
            o.insert("acceleration".into(), json!(acceleration));
            o.insert("torque".into(), json!(torque));
            o.insert("direction".into(), json!(direction));
        }
        Message::MotSetDefaults => {
            o.insert("message".into(), json!("mot_set_defaults"));
        }
        Message::MotBrakeSet => {
            o.insert("message".into(), json!("mot_brake_set"));
        }
        Message::MotBrakeRelease => {
            o.insert("message".into(), json!("mot_brake_release"));
        }
        Message::SysStatusRequest => {
            o.insert("message".into(), json!("sys_status_request"));
        }
        Message::SysStatus {
            timestamp,
            volts,
            brake,
        } => {
            o.insert("message".into(), json!("sys_status"));
            o.insert("timestamp".into(), json!(timestamp));
            o.insert("volts_raw".into(), json!(volts));
            o.insert("brake".into(), json!(brake));
        }
        Message::Other(p) => {
            o.insert("message".into(), json!("other"));
            o.insert("data".into(), json!(p.data));
        }
    }
    v
}

fn decode_rflex(
    bytes: &[u8],
    emit: &mut dyn FnMut(Value) -> anyhow::Result<()>,
) -> anyhow::Result<()> {
    let mut d = PacketDeframer::new();
    d.push(bytes);
    let (mut packets, mut rejected) = (0u64, 0u64);
    while let Some(ev) = d.pop() {
        let v = match ev {
            PacketEvent::Packet(p) => match Message::from_packet(&p) {
                Ok(m) => {
                    packets += 1;
                    rflex_json(&m, &p)
                }
                Err(e) => {
                    rejected += 1;
                    json!({"kind": "bad_packet", "error": e.to_string()})
                }
            },
            PacketEvent::Skipped { bytes } => json!({"kind": "skipped", "bytes": bytes}),
            PacketEvent::Rejected(e) => {
                rejected += 1;
                json!({"kind": "rejected", "error": e.to_string()})
            }
        };
        emit(v)?;
    }
    emit(json!({"kind": "summary", "bytes": bytes.len(), "packets": packets, "rejected": rejected}))
}

fn decode_arduino(
    bytes: &[u8],
    emit: &mut dyn FnMut(Value) -> anyhow::Result<()>,
) -> anyhow::Result<()> {
    use arduino::{decode_reply, decode_request, LineSplitter, Reply, Request};
    let mut sp = LineSplitter::new();
    sp.push(bytes);
    if !bytes.ends_with(b"\r") && !bytes.ends_with(b"\n") {
        sp.push(b"\r"); // the last line had no terminator
    }
    let mut n = 0u64;
    while let Some(l) = sp.pop() {
        n += 1;
        let v = match l {
            Err(e) => json!({"line": n, "kind": "bad_line", "error": e.to_string()}),
            Ok(line) => {
                let text = String::from_utf8_lossy(&line).into_owned();
                if line.is_empty() {
                    continue;
                }
                // A sniffed line is either a reply or a request: try replies first (they are
                // unambiguous: two integers, OK, Invalid Command, one integer).
                match decode_reply(&Request::ReadEncoders, &line) {
                    Ok(Reply::Encoders { left, right }) => {
                        json!({"line": n, "kind": "encoders", "left": left, "right": right})
                    }
                    Ok(Reply::InvalidCommand) => json!({"line": n, "kind": "invalid_command",
                        "hint": "firmware built without USE_BASE if this answered e/m/r/u"}),
                    _ => match decode_reply(&Request::GetBaud, &line) {
                        Ok(Reply::Ok) => json!({"line": n, "kind": "ok"}),
                        Ok(Reply::Value(x)) => json!({"line": n, "kind": "value", "value": x}),
                        _ => match decode_request(&line) {
                            Ok(r) if line[0].is_ascii_alphabetic() => {
                                json!({"line": n, "kind": "request", "request": format!("{r:?}")})
                            }
                            Ok(_) => json!({"line": n, "kind": "bad_line", "text": text,
                                            "error": "neither a reply nor a command letter"}),
                            Err(e) => json!({"line": n, "kind": "bad_line", "text": text,
                                             "error": e.to_string()}),
                        },
                    },
                }
            }
        };
        emit(v)?;
    }
    emit(json!({"kind": "summary", "bytes": bytes.len(), "lines": n}))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn hex_parser_accepts_spaced_and_prefixed_and_names_bad_tokens() {
        assert_eq!(
            parse_hex("02 80\n0x03 00a0").unwrap(),
            vec![2, 0x80, 3, 0, 0xA0]
        );
        let e = parse_hex("02 8").unwrap_err().to_string();
        assert!(e.contains("token 2"), "{e}");
        let e = format!("{:#}", parse_hex("02 zz").unwrap_err());
        assert!(e.contains("not hexadecimal"), "{e}");
    }
}
