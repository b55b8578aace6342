//! A minimal scripted LMS 2xx peer for the session and pty tests (the full emulator lives in
//! `fuzzyloc_emu`). It speaks through the crate's own codec, listens only at its current rate,
//! answers with ACK + reply, sends the baud-switch reply at the old rate, and streams `0xB0` scans
//! whose values are a deterministic function of the scan number.
#![allow(dead_code)]

use fuzzyloc_codecs::sick::protocol::*;

#[derive(Debug)]
pub struct FakeLms {
    pub baud: Baud,
    pub variant: Variant,
    pub config: LmsConfig,
    pub streaming: bool,
    pub install_mode: bool,
    pub config_writes: u32,
    pub scans_sent: u64,
    pub commands: Vec<Command>,
    deframer: Deframer,
    frame: Vec<u8>,
}

/// Range count of beam `i` in scan `k` (mm): distinct per scan so equality checks bite.
pub fn scan_value(k: u64, i: usize) -> u16 {
    (500 + (k as usize * 37 + i * 11) % 7000) as u16
}

impl FakeLms {
    pub fn new(units: Units) -> Self {
        Self {
            baud: Baud::B9600,
            variant: Variant::A180_R100,
            config: LmsConfig::factory(34, units),
            streaming: false,
            install_mode: false,
            config_writes: 0,
            scans_sent: 0,
            commands: Vec::new(),
            deframer: Deframer::new(DeframerConfig::TO_LMS),
            frame: Vec::new(),
        }
    }

    pub fn power_on(&self, out: &mut Vec<u8>) {
        encode_reply(
            &Reply::PowerOn {
                text: b"LMS200;301063;V02.10 ".to_vec(),
            },
            StatusByte::OK,
            out,
        );
    }

    pub fn units(&self) -> Units {
        self.config.units().unwrap_or(Units::Centimetres)
    }

    /// The next scan telegram (and its expected values).
    pub fn scan(&mut self, out: &mut Vec<u8>) -> Vec<u16> {
        let n = self.variant.n_values();
        let values: Vec<u16> = (0..n).map(|i| scan_value(self.scans_sent, i)).collect();
        let reply = Reply::Scan(ScanTelegram {
            info: ScanInfo {
                n_values: n as u16,
                partial_index: 0,
                partial: false,
                bit10: false,
                units: self.units(),
            },
            values: values.clone(),
            realtime_index: None,
        });
        encode_reply(&reply, StatusByte::OK, out);
        self.scans_sent += 1;
        values
    }

    /// Bytes the host sent (already filtered for rate mismatch by the caller). Returns the
    /// replies as (rate they are sent at, bytes).
    pub fn receive(&mut self, bytes: &[u8]) -> Vec<(Baud, Vec<u8>)> {
        self.deframer.push(bytes);
        let mut out = Vec::new();
        while let Some(ev) = self.deframer.pop(&mut self.frame) {
            let DeframeEvent::Frame { .. } = ev else {
                continue;
            };
            let cmd = match decode_command(&self.frame) {
                Ok(c) => c,
                Err(_) => {
                    out.push((self.baud, vec![NAK]));
                    continue;
                }
            };
            self.commands.push(cmd.clone());
            let mut b = vec![ACK];
            let st = StatusByte::OK;
            let mut next_baud = None;
            match &cmd {
                Command::SwitchMode(OperatingMode::RequestOnly) => {
                    self.streaming = false;
                    self.install_mode = false;
                    encode_reply(&Reply::ModeSwitch(ModeSwitchResult::Ok), st, &mut b);
                }
                Command::SwitchMode(OperatingMode::Continuous) => {
                    self.streaming = true;
                    encode_reply(&Reply::ModeSwitch(ModeSwitchResult::Ok), st, &mut b);
                }
                Command::SwitchMode(OperatingMode::Installation { password }) => {
                    let ok = *password == DEFAULT_PASSWORD;
                    self.install_mode = ok;
                    let r = if ok {
                        ModeSwitchResult::Ok
                    } else {
                        ModeSwitchResult::WrongPassword
                    };
                    encode_reply(&Reply::ModeSwitch(r), st, &mut b);
                }
                Command::SwitchMode(OperatingMode::Baud(nb)) => {
                    encode_reply(&Reply::ModeSwitch(ModeSwitchResult::Ok), st, &mut b);
                    next_baud = Some(*nb);
                }
                Command::RequestType => encode_reply(
                    &Reply::Type {
                        text: b"LMS200;30106".to_vec(),
                    },
                    st,
                    &mut b,
                ),
                Command::RequestStatus => {
                    let s = LmsStatus::synthetic(
                        if self.streaming { 0x24 } else { 0x25 },
                        self.variant,
                        self.units(),
                        self.config.measuring_mode(),
                        self.baud,
                    );
                    encode_reply(&Reply::Status(Box::new(s)), st, &mut b);
                }
                Command::ReadConfig => {
                    encode_reply(&Reply::Config(self.config.clone()), st, &mut b)
                }
                Command::WriteConfig(c) => {
                    let accepted = self.install_mode;
                    if accepted {
                        self.config = c.clone();
                        self.config_writes += 1;
                    }
                    encode_reply(
                        &Reply::ConfigWritten {
                            accepted,
                            config: self.config.clone(),
                        },
                        st,
                        &mut b,
                    );
                }
                Command::SetVariant(v) => {
                    let accepted = v.is_supported() && !self.streaming;
                    if accepted {
                        self.variant = *v;
                    }
                    encode_reply(
                        &Reply::Variant {
                            accepted,
                            variant: self.variant,
                        },
                        st,
                        &mut b,
                    );
                }
                _ => encode_reply(&Reply::NotAcknowledged { data: vec![] }, st, &mut b),
            }
            out.push((self.baud, b));
            if let Some(nb) = next_baud {
                self.baud = nb;
            }
        }
        out
    }
}
