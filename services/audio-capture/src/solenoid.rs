//! The solenoid that taps: none (simulation, replay), a GPIO line through the Linux GPIO
//! character device (`/dev/gpiochipN`, feature `gpio`), or a command byte string to a
//! microcontroller on a serial port (feature `serial`).

use std::time::Duration;

use crate::backend::CaptureError;

/// Fires one tap.
pub trait Solenoid: Send {
    fn name(&self) -> &'static str;
    fn fire(&mut self) -> Result<(), CaptureError>;
}

/// For backends whose sound needs no solenoid (simulation, replay).
pub struct NoSolenoid;

impl Solenoid for NoSolenoid {
    fn name(&self) -> &'static str {
        "none"
    }

    fn fire(&mut self) -> Result<(), CaptureError> {
        Ok(())
    }
}

/// A solenoid driver on one GPIO output line: high for `pulse`, then low.
#[cfg(feature = "gpio")]
pub struct GpioSolenoid {
    line: gpio_cdev::LineHandle,
    pulse: Duration,
}

#[cfg(feature = "gpio")]
impl GpioSolenoid {
    pub fn open(chip: &std::path::Path, line: u32, pulse: Duration) -> Result<Self, CaptureError> {
        let error = |e: gpio_cdev::Error| {
            CaptureError::Solenoid(format!("{} line {line}: {e}", chip.display()))
        };
        let mut chip_handle = gpio_cdev::Chip::new(chip).map_err(error)?;
        let line = chip_handle
            .get_line(line)
            .map_err(error)?
            .request(gpio_cdev::LineRequestFlags::OUTPUT, 0, "tapmap-tap-head")
            .map_err(error)?;
        Ok(Self { line, pulse })
    }
}

#[cfg(feature = "gpio")]
impl Solenoid for GpioSolenoid {
    fn name(&self) -> &'static str {
        "gpio"
    }

    fn fire(&mut self) -> Result<(), CaptureError> {
        let error = |e: gpio_cdev::Error| CaptureError::Solenoid(format!("GPIO: {e}"));
        self.line.set_value(1).map_err(error)?;
        std::thread::sleep(self.pulse);
        self.line.set_value(0).map_err(error)
    }
}

/// A microcontroller that fires the solenoid when it reads `command` on a serial port.
#[cfg(feature = "serial")]
pub struct SerialSolenoid {
    port: Box<dyn serialport::SerialPort>,
    command: Vec<u8>,
}

#[cfg(feature = "serial")]
impl SerialSolenoid {
    pub fn open(path: &str, baud_rate: u32, command: &[u8]) -> Result<Self, CaptureError> {
        let port = serialport::new(path, baud_rate)
            .timeout(Duration::from_millis(500))
            .open()
            .map_err(|e| CaptureError::Solenoid(format!("{path}: {e}")))?;
        Ok(Self {
            port,
            command: command.to_vec(),
        })
    }
}

#[cfg(feature = "serial")]
impl Solenoid for SerialSolenoid {
    fn name(&self) -> &'static str {
        "serial"
    }

    fn fire(&mut self) -> Result<(), CaptureError> {
        use std::io::Write;
        self.port
            .write_all(&self.command)
            .and_then(|()| self.port.flush())
            .map_err(|e| CaptureError::Solenoid(format!("serial: {e}")))
    }
}

/// How long after the recording starts the solenoid fires (the clip's pre-trigger), as in the
/// synthesised data (onset at 0.1 s).
pub const PRE_TRIGGER: Duration = Duration::from_millis(100);
