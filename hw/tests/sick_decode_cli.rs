//! `fuzzyloc-hw decode`: JSON lines for every frame and event, exit 0 with bad frames in the file.

use std::process::Command as Process;

use fuzzyloc_codecs::sick::protocol::*;
use serde_json::Value;

fn decode(kind: &str, file: &std::path::Path, extra: &[&str]) -> (bool, Vec<Value>, String) {
    let out = Process::new(env!("CARGO_BIN_EXE_fuzzyloc-hw"))
        .args(["decode", kind])
        .arg(file)
        .args(extra)
        .output()
        .unwrap();
    let lines = String::from_utf8(out.stdout)
        .unwrap()
        .lines()
        .map(|l| serde_json::from_str(l).expect("every line is JSON"))
        .collect();
    (
        out.status.success(),
        lines,
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

fn hex_text(b: &[u8]) -> String {
    b.iter()
        .map(|x| format!("{x:02X}"))
        .collect::<Vec<_>>()
        .join(" ")
}

#[test]
fn lms_capture_with_good_and_bad_frames() {
    let mut cap = Vec::new();
    encode(&Command::SwitchMode(OperatingMode::Continuous), &mut cap);
    cap.push(ACK);
    encode_reply(
        &Reply::ModeSwitch(ModeSwitchResult::Ok),
        StatusByte::OK,
        &mut cap,
    );
    let values = vec![1000u16, 0x1FFF, 2500];
    let scan = Reply::Scan(ScanTelegram {
        info: ScanInfo {
            n_values: 3,
            partial_index: 0,
            partial: false,
            bit10: false,
            units: Units::Millimetres,
        },
        values,
        realtime_index: None,
    });
    encode_reply(&scan, StatusByte::OK, &mut cap);
    let mut bad = Vec::new();
    encode_reply(&scan, StatusByte::OK, &mut bad);
    let n = bad.len();
    bad[n - 1] ^= 0x55;
    cap.extend(&bad);
    cap.extend([0x02, 0x80, 0xFF, 0x7F, NAK]);
    let dir = tempfile::tempdir().unwrap();
    let hexf = dir.path().join("cap.hex");
    std::fs::write(&hexf, hex_text(&cap)).unwrap();
    let rawf = dir.path().join("cap.bin");
    std::fs::write(&rawf, &cap).unwrap();
    for f in [&hexf, &rawf] {
        let (ok, lines, err) = decode("lms", f, &[]);
        assert!(ok, "{err}");
        let kinds: Vec<&str> = lines.iter().map(|l| l["kind"].as_str().unwrap()).collect();
        assert_eq!(
            kinds[..4],
            ["command", "ack", "mode_switch", "scan"],
            "{kinds:?}"
        );
        assert_eq!(lines[0]["offset"], 0);
        assert_eq!(lines[3]["units"], "Millimetres");
        assert_eq!(lines[3]["ranges_m"][0], 1.0);
        assert!(
            lines[3]["ranges_m"][1].is_null(),
            "reserved code 8191 → null (NaN)"
        );
        assert_eq!(lines[3]["reserved_values"], 1);
        assert!(lines
            .iter()
            .any(|l| l["kind"] == "resync" && l["crc"] == "bad"));
        assert!(lines
            .iter()
            .any(|l| l["kind"] == "resync" && l["reason"].as_str().unwrap().contains("32767")));
        assert!(lines.iter().any(|l| l["kind"] == "nak"));
        let summary = lines.last().unwrap();
        assert_eq!(summary["kind"], "summary");
        assert_eq!(summary["frames"], 3);
        assert_eq!(summary["crc_errors"], 1);
    }
}

#[test]
fn rflex_and_arduino_captures_and_unreadable_files() {
    let dir = tempfile::tempdir().unwrap();
    let rf = dir.path().join("rflex.hex");
    std::fs::write(
        &rf,
        "1B 02 02 05 21 19 00 00 00 00 00 01 23 45 00 00 01 62 BA 00 00 23 79 00 00 00 00 00 00 00 00 DB 1B 03\n\
         1B 02 02 00 0C 00 0F 1B 03",
    )
    .unwrap();
    let (ok, lines, err) = decode("rflex", &rf, &[]);
    assert!(ok, "{err}");
    assert_eq!(lines[0]["message"], "mot_system_report");
    assert_eq!(lines[0]["report"]["position"], 90810);
    assert_eq!(lines[1]["kind"], "rejected");
    assert!(lines[1]["error"].as_str().unwrap().contains("checksum"));

    let ar = dir.path().join("arduino.txt");
    std::fs::write(&ar, "e\r1234 -567\r\nInvalid Command\r\n").unwrap();
    let (ok, lines, _) = decode("arduino", &ar, &[]);
    assert!(ok);
    assert_eq!(lines[0]["kind"], "request");
    assert_eq!(
        (lines[1]["left"].as_i64(), lines[1]["right"].as_i64()),
        (Some(1234), Some(-567))
    );
    assert!(lines[2]["hint"].as_str().unwrap().contains("USE_BASE"));

    let (ok, _, err) = decode("lms", &dir.path().join("missing.hex"), &[]);
    assert!(!ok && err.contains("cannot read capture"), "{err}");
    let badhex = dir.path().join("bad.hex");
    std::fs::write(&badhex, "02 8").unwrap();
    let (ok, _, err) = decode("lms", &badhex, &["--format", "hex"]);
    assert!(!ok && err.contains("token 2"), "{err}");
}
