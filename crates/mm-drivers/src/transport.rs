//! The byte link under the serial drivers: a small [`Transport`] trait and its serial-port
//! implementation ([`SerialTransport`], `serialport` without libudev).
//!
//! Drivers are generic over the trait, so tests run them over a pty pair
//! ([`SerialTransport::pty_pair`]) against a fake device, and a lab runs them over the real
//! port ([`SerialTransport::open`]). A pty does not enforce baud rate, parity or stop bits, so
//! the settings a driver asks for are kept in [`SerialSettings`] for tests to check.

use std::io::{self, Read, Write};
use std::time::Duration;

use serialport::{ClearBuffer, DataBits, FlowControl, Parity, SerialPort, StopBits};

/// A bidirectional byte link with read timeouts.
pub trait Transport: Send {
    /// Writes all of `bytes` (and flushes them to the device).
    fn write_all(&mut self, bytes: &[u8]) -> io::Result<()>;

    /// Reads what is available into `buf`, waiting at most `timeout` for the first byte.
    /// Returns `Ok(0)` when nothing arrived in time.
    fn read(&mut self, buf: &mut [u8], timeout: Duration) -> io::Result<usize>;

    /// Discards input received but not yet read.
    fn clear_input(&mut self) -> io::Result<()>;

    /// Changes the line speed (a no-op on links without one).
    fn set_baud_rate(&mut self, baud: u32) -> io::Result<()>;
}

/// Serial line settings, as the driver configured them.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct SerialSettings {
    /// Bits per second.
    pub baud: u32,
    /// Data bits per character (8 for every device here).
    pub data_bits: u8,
    /// Stop bits (1 for every device here).
    pub stop_bits: u8,
    /// Parity bit (none for every device here).
    pub parity: bool,
    /// RTS/CTS hardware flow control.
    pub rts_cts: bool,
}

impl SerialSettings {
    /// 8 data bits, no parity, 1 stop bit, no flow control, at `baud`.
    pub const fn eight_n_one(baud: u32) -> Self {
        Self {
            baud,
            data_bits: 8,
            stop_bits: 1,
            parity: false,
            rts_cts: false,
        }
    }

    /// The `serialport` builder for `path` with these settings.
    pub fn builder(&self, path: &str) -> serialport::SerialPortBuilder {
        serialport::new(path, self.baud)
            .data_bits(match self.data_bits {
                5 => DataBits::Five,
                6 => DataBits::Six,
                7 => DataBits::Seven,
                _ => DataBits::Eight,
            })
            .stop_bits(if self.stop_bits == 2 {
                StopBits::Two
            } else {
                StopBits::One
            })
            .parity(if self.parity { Parity::Even } else { Parity::None })
            .flow_control(if self.rts_cts {
                FlowControl::Hardware
            } else {
                FlowControl::None
            })
    }
}

/// A [`Transport`] over a serial port (a real one, or one end of a pty pair).
pub struct SerialTransport {
    port: Box<dyn SerialPort>,
}

impl std::fmt::Debug for SerialTransport {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("SerialTransport")
            .field("port", &self.port.name())
            .finish()
    }
}

impl SerialTransport {
    /// Opens the serial port at `path` (`/dev/ttyUSB0`, `COM3`) with `settings`.
    pub fn open(path: &str, settings: SerialSettings) -> Result<Self, serialport::Error> {
        let port = settings
            .builder(path)
            .timeout(Duration::from_millis(100))
            .open()?;
        Ok(Self { port })
    }
}

#[cfg(unix)]
impl SerialTransport {
    /// A pty pair for tests: `(device side, driver side)`. `serialport` sets the driver side
    /// raw; a Linux pty master is raw from the start, so bytes pass unchanged both ways (no
    /// echo, no CR/LF translation).
    pub fn pty_pair() -> Result<(Self, Self), serialport::Error> {
        let (master, slave) = serialport::TTYPort::pair()?;
        Ok((Self::new(Box::new(master)), Self::new(Box::new(slave))))
    }
}

impl SerialTransport {
    /// Wraps an open port.
    pub fn new(port: Box<dyn SerialPort>) -> Self {
        Self { port }
    }

    /// The wrapped port.
    pub fn port(&self) -> &dyn SerialPort {
        self.port.as_ref()
    }
}

/// `serialport` keeps only nix's description of an errno; EIO ("I/O error": the other end of
/// a pty closed, a USB adapter unplugged) becomes a broken pipe, so it reads as a
/// disconnection.
fn gone_if_eio(e: io::Error) -> io::Error {
    if e.kind() == io::ErrorKind::Other && e.to_string() == "I/O error" {
        io::Error::new(io::ErrorKind::BrokenPipe, "serial line gone (EIO)")
    } else {
        e
    }
}

impl Transport for SerialTransport {
    fn write_all(&mut self, bytes: &[u8]) -> io::Result<()> {
        self.port.write_all(bytes).map_err(gone_if_eio)?;
        self.port.flush().map_err(gone_if_eio)
    }

    fn read(&mut self, buf: &mut [u8], timeout: Duration) -> io::Result<usize> {
        if buf.is_empty() {
            return Ok(0);
        }
        self.port.set_timeout(timeout).map_err(io::Error::from)?;
        match self.port.read(buf) {
            Ok(n) => Ok(n),
            Err(e) if e.kind() == io::ErrorKind::TimedOut || e.kind() == io::ErrorKind::WouldBlock => Ok(0),
            Err(e) => Err(gone_if_eio(e)),
        }
    }

    fn clear_input(&mut self) -> io::Result<()> {
        self.port
            .clear(ClearBuffer::Input)
            .map_err(|e| gone_if_eio(io::Error::from(e)))
    }

    fn set_baud_rate(&mut self, baud: u32) -> io::Result<()> {
        self.port.set_baud_rate(baud).map_err(io::Error::from)
    }
}

/// Reads into `line` until `terminator`, or until `timeout` (real time) has passed without a
/// complete line. Returns `Ok(true)` when a line ended (the terminator is not kept).
pub fn read_until<T: Transport + ?Sized>(
    transport: &mut T,
    line: &mut Vec<u8>,
    terminator: u8,
    timeout: Duration,
    max_len: usize,
) -> io::Result<bool> {
    let clock = mm_core::RealClock::new();
    let mut byte = [0u8; 1];
    loop {
        let waited = mm_core::Clock::now(&clock).saturating_since(mm_core::Timestamp::ZERO);
        let Some(left) = timeout.checked_sub(waited) else {
            return Ok(false);
        };
        if transport.read(&mut byte, left)? == 0 {
            return Ok(false);
        }
        if byte[0] == terminator {
            return Ok(true);
        }
        if line.len() < max_len {
            line.push(byte[0]);
        }
    }
}

/// Reads exactly `buf.len()` bytes within `timeout` (real time). Returns how many arrived.
pub fn read_exact_within<T: Transport + ?Sized>(
    transport: &mut T,
    buf: &mut [u8],
    timeout: Duration,
) -> io::Result<usize> {
    let clock = mm_core::RealClock::new();
    let mut got = 0;
    while got < buf.len() {
        let waited = mm_core::Clock::now(&clock).saturating_since(mm_core::Timestamp::ZERO);
        let Some(left) = timeout.checked_sub(waited) else {
            break;
        };
        let n = transport.read(&mut buf[got..], left)?;
        if n == 0 {
            break;
        }
        got += n;
    }
    Ok(got)
}

#[cfg(all(test, unix))]
mod tests {
    use super::*;

    #[test]
    fn pty_pair_passes_every_byte_unchanged_both_ways() {
        let (mut device, mut driver) = SerialTransport::pty_pair().unwrap();
        let all: Vec<u8> = (0..=255u8).collect();
        driver.write_all(&all).unwrap();
        let mut got = vec![0u8; 256];
        assert_eq!(
            read_exact_within(&mut device, &mut got, Duration::from_secs(2)).unwrap(),
            256
        );
        assert_eq!(got, all);
        device.write_all(&all).unwrap();
        let mut back = vec![0u8; 256];
        assert_eq!(
            read_exact_within(&mut driver, &mut back, Duration::from_secs(2)).unwrap(),
            256
        );
        assert_eq!(back, all);
        // Nothing echoed back to the writer.
        let mut extra = [0u8; 1];
        assert_eq!(driver.read(&mut extra, Duration::from_millis(20)).unwrap(), 0);
        assert_eq!(device.read(&mut extra, Duration::from_millis(20)).unwrap(), 0);
    }

    #[test]
    fn settings_build_the_requested_builder() {
        let s = SerialSettings::eight_n_one(128_000);
        let expected = serialport::new("/dev/null", 128_000)
            .data_bits(DataBits::Eight)
            .stop_bits(StopBits::One)
            .parity(Parity::None)
            .flow_control(FlowControl::None);
        assert_eq!(s.builder("/dev/null"), expected);
        assert_ne!(SerialSettings::eight_n_one(9600).builder("/dev/null"), expected);
    }
}
