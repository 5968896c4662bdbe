"""The real Falcon link: an FTDI USB serial transport (via ``pyftdi``), loading the user's firmware.

ladjax never ships Falcon firmware. Pass the path of the firmware file that came with your
device's SDK; :meth:`FtdiTransport.open` checks for the library, the file and the device and
fails with a :class:`~ladjax.io.falcon.device.DeviceUnavailable` that says which one is
missing.

The loading sequence (reset, bootloader baud rate, stream the image and check its echo, switch
to the run baud rate) is parametrised by :class:`FirmwareLoad`; it has not been validated on
hardware by the ladjax developers. Check it against your unit before relying on it.
"""

from __future__ import annotations

import os
from dataclasses import dataclass

from ladjax.io.falcon.device import DeviceUnavailable

FALCON_VENDOR = 0x0403
FALCON_PRODUCT = 0xCB48


@dataclass(frozen=True)
class FirmwareLoad:
    """Parameters of the firmware upload and of the running link.

    Attributes:
        boot_baud: baud rate of the bootloader [bit/s].
        run_baud: baud rate once the firmware runs [bit/s].
        block: bytes per upload write.
        verify_echo: whether the bootloader echoes each block (compared byte for byte).
        latency_ms: the FTDI latency timer once running [ms] (1 for a 1 kHz loop).
    """

    boot_baud: int = 9600
    run_baud: int = 1_456_312
    block: int = 128
    verify_echo: bool = True
    latency_ms: int = 1


def _import_ftdi():
    try:
        from pyftdi.ftdi import Ftdi  # type: ignore[import-not-found]
    except ImportError as err:
        raise DeviceUnavailable(
            "the FTDI Falcon backend needs pyftdi (`pip install pyftdi`) and libusb; "
            "use --falcon sim for the simulated device"
        ) from err
    return Ftdi


class FtdiTransport:
    """Byte link to a Falcon over FTDI USB (vendor 0x0403, product 0xcb48).

    Args:
        firmware: path to *your* firmware file (never bundled with ladjax).
        index: which Falcon when several are plugged in (0-based).
        serial: select the device by USB serial number instead of index.
        load: upload and link parameters.
        ftdi_factory: for tests: a callable returning an object with pyftdi's ``Ftdi`` API
            (and ``find_all``); default ``pyftdi.ftdi.Ftdi``.
    """

    def __init__(
        self,
        firmware: str | os.PathLike,
        index: int = 0,
        serial: str | None = None,
        load: FirmwareLoad | None = None,
        ftdi_factory=None,
    ) -> None:
        self.firmware = os.fspath(firmware) if firmware is not None else None
        self.index = int(index)
        self.serial = serial
        self.load = load or FirmwareLoad()
        self._factory = ftdi_factory
        self._dev = None

    def _read_firmware(self) -> bytes:
        if not self.firmware:
            raise DeviceUnavailable(
                "firmware: the real Falcon needs its firmware file; pass the path of the file "
                "from your device's SDK (ladjax does not ship it)"
            )
        if not os.path.isfile(self.firmware):
            raise DeviceUnavailable(f"firmware: no such file {self.firmware!r}")
        with open(self.firmware, "rb") as f:
            image = f.read()
        if not image:
            raise DeviceUnavailable(f"firmware: {self.firmware!r} is empty")
        return image

    def open(self) -> None:
        image = self._read_firmware()
        ftdi_cls = self._factory if self._factory is not None else _import_ftdi()
        found = list(ftdi_cls.find_all([(FALCON_VENDOR, FALCON_PRODUCT)]))
        if not found:
            raise DeviceUnavailable(
                f"no Falcon found (USB {FALCON_VENDOR:04x}:{FALCON_PRODUCT:04x}); check the "
                "cable, power and USB permissions (udev rule)"
            )
        if self.serial is None and self.index >= len(found):
            raise DeviceUnavailable(
                f"index: Falcon {self.index} requested but only {len(found)} found"
            )
        dev = ftdi_cls()
        try:
            if self.serial is not None:
                dev.open(FALCON_VENDOR, FALCON_PRODUCT, serial=self.serial)
            else:
                dev.open(FALCON_VENDOR, FALCON_PRODUCT, index=self.index)
        except Exception as err:
            raise DeviceUnavailable(f"could not open the Falcon: {err}") from err
        self._dev = dev
        try:
            self._upload(image)
        except Exception:
            self.close()
            raise

    def _upload(self, image: bytes) -> None:
        dev, ld = self._dev, self.load
        dev.set_baudrate(ld.boot_baud)
        dev.set_dtr(False)
        dev.set_rts(True)
        dev.set_dtr(True)
        dev.purge_buffers()
        for start in range(0, len(image), ld.block):
            block = image[start : start + ld.block]
            dev.write_data(block)
            if ld.verify_echo:
                echo = bytearray()
                for _ in range(100):
                    echo += dev.read_data(len(block) - len(echo))
                    if len(echo) >= len(block):
                        break
                if bytes(echo) != block:
                    raise DeviceUnavailable(
                        f"firmware upload failed at byte {start}: the device did not echo the "
                        "block (wrong firmware file, or a unit that needs another loader)"
                    )
        dev.set_baudrate(ld.run_baud)
        dev.set_latency_timer(ld.latency_ms)
        dev.purge_buffers()

    def close(self) -> None:
        if self._dev is not None:
            try:
                self._dev.close()
            finally:
                self._dev = None

    def write(self, data: bytes) -> None:
        if self._dev is None:
            raise OSError("Falcon link is not open")
        try:
            self._dev.write_data(data)
        except Exception as err:
            raise OSError(str(err)) from err

    def read(self) -> bytes:
        if self._dev is None:
            raise OSError("Falcon link is not open")
        try:
            return bytes(self._dev.read_data(256))
        except Exception as err:
            raise OSError(str(err)) from err
