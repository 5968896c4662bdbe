"""A fake USB stack at the pyusb level: an FTDI chip (vendor 0x0403, product 0xcb48) with a
Falcon behind it, for testing the ``--falcon ftdi`` path through the real pyftdi.

:class:`FakeFalconBackend` is a pyusb ``IBackend``: pyusb and pyftdi enumerate it, read its
descriptors and strings, claim it and send it FTDI control requests exactly as they would a
real device. Behind the chip, the unit starts in its bootloader, which echoes every byte
(the firmware upload check); the first ``SET_BAUDRATE`` request after the upload (the
switch to the run rate) starts the "firmware", a :class:`~ladjax.io.falcon.sim.SimFirmware`
that answers the host's 16-byte frames with encoder frames. Bulk IN packets carry FTDI's
two modem-status bytes, as the chip sends them.
"""

from __future__ import annotations

import array
import threading
from types import SimpleNamespace

import usb.backend

from ladjax.io.clock import MonotonicClock
from ladjax.io.falcon import SimFirmware

VENDOR, PRODUCT = 0x0403, 0xCB48
SIO_RESET, SIO_SET_BAUDRATE = 0x00, 0x03
PACKET = 64


def _desc(**kw):
    kw.setdefault("extra_descriptors", [])
    return SimpleNamespace(**kw)


class FakeFalcon:
    """One emulated unit: bootloader echo, then the simulated firmware."""

    def __init__(self, serial: str, address: int, hand=None) -> None:
        self.serial = serial
        self.address = address
        self.hand = hand
        self.running = False
        self.baud_requests = 0
        self.uploaded = bytearray()
        self.firmware: SimFirmware | None = None
        self.out = bytearray()
        self.frames_in = 0
        self.lock = threading.Lock()

    def control(self, request: int, value: int) -> None:
        with self.lock:
            if request == SIO_SET_BAUDRATE:
                self.baud_requests += 1
                if self.uploaded and not self.running:  # the run rate, after the upload
                    self.running = True
                    kwargs = {} if self.hand is None else {"hand": self.hand}
                    self.firmware = SimFirmware(MonotonicClock(), **kwargs)
                    self.firmware.open()
            elif request == SIO_RESET and value in (1, 2):  # purge RX / TX
                self.out.clear()

    def write(self, data: bytes) -> None:
        with self.lock:
            if not self.running:
                self.uploaded += data
                self.out += data  # the bootloader echoes
            else:
                self.frames_in += len(data) // 16
                self.firmware.write(bytes(data))
                self.out += self.firmware.read()

    def read(self, n: int) -> bytes:
        """Up to ``n`` bytes of bulk IN: each 64-byte packet starts with the two status
        bytes (modem, line), as the chip sends them."""
        out = bytearray()
        with self.lock:
            while len(out) + 2 <= n:
                take = bytes(self.out[: min(PACKET, n - len(out)) - 2])
                del self.out[: len(take)]
                out += b"\x01\x60" + take
                if not self.out:
                    break
        return bytes(out)


class FakeFalconBackend(usb.backend.IBackend):
    """Enumerates the given :class:`FakeFalcon` units as FTDI devices."""

    def __init__(self, units: list[FakeFalcon]) -> None:
        self.units = units

    # --- enumeration and descriptors
    def enumerate_devices(self):
        yield from self.units

    def get_device_descriptor(self, dev):
        return _desc(
            bLength=18,
            bDescriptorType=1,
            bcdUSB=0x0200,
            bDeviceClass=0,
            bDeviceSubClass=0,
            bDeviceProtocol=0,
            bMaxPacketSize0=8,
            idVendor=VENDOR,
            idProduct=PRODUCT,
            bcdDevice=0x0600,  # an FT232R
            iManufacturer=1,
            iProduct=2,
            iSerialNumber=3,
            bNumConfigurations=1,
            address=dev.address,
            bus=1,
            port_number=dev.address,
            port_numbers=(dev.address,),
            speed=2,
        )

    def get_configuration_descriptor(self, dev, config):
        return _desc(
            bLength=9,
            bDescriptorType=2,
            wTotalLength=32,
            bNumInterfaces=1,
            bConfigurationValue=1,
            iConfiguration=0,
            bmAttributes=0x80,
            bMaxPower=45,
        )

    def get_interface_descriptor(self, dev, intf, alt, config):
        return _desc(
            bLength=9,
            bDescriptorType=4,
            bInterfaceNumber=0,
            bAlternateSetting=0,
            bNumEndpoints=2,
            bInterfaceClass=0xFF,
            bInterfaceSubClass=0xFF,
            bInterfaceProtocol=0xFF,
            iInterface=2,
        )

    def get_endpoint_descriptor(self, dev, ep, intf, alt, config):
        address = 0x81 if ep == 0 else 0x02
        return _desc(
            bLength=7,
            bDescriptorType=5,
            bEndpointAddress=address,
            bmAttributes=2,
            wMaxPacketSize=PACKET,
            bInterval=0,
            bRefresh=0,
            bSynchAddress=0,
        )

    # --- handles
    def open_device(self, dev):
        return dev

    def close_device(self, dev_handle):
        pass

    def set_configuration(self, dev_handle, config_value):
        pass

    def get_configuration(self, dev_handle):
        return 1

    def set_interface_altsetting(self, dev_handle, intf, altsetting):
        pass

    def claim_interface(self, dev_handle, intf):
        pass

    def release_interface(self, dev_handle, intf):
        pass

    def reset_device(self, dev_handle):
        pass

    def is_kernel_driver_active(self, dev_handle, intf):
        return False

    def detach_kernel_driver(self, dev_handle, intf):
        pass

    def attach_kernel_driver(self, dev_handle, intf):
        pass

    # --- transfers
    def _string(self, dev, index: int) -> bytes:
        if index == 0:
            body = b"\x09\x04"  # US English
        else:
            text = {1: "Novint", 2: "Falcon HAPTIC", 3: dev.serial}.get(index, "")
            body = text.encode("utf-16-le")
        return bytes([len(body) + 2, 3]) + body

    def ctrl_transfer(self, dev_handle, bmRequestType, bRequest, wValue, wIndex, data, timeout):
        if bmRequestType & 0x80:  # IN
            if bRequest == 6 and (wValue >> 8) == 3:  # GET_DESCRIPTOR(string)
                s = self._string(dev_handle, wValue & 0xFF)[: len(data)]
                data[: len(s)] = array.array("B", s)
                return len(s)
            if bRequest == 0x90:  # read EEPROM word
                data[:2] = array.array("B", b"\xff\xff")
                return 2
            n = len(data)
            data[:n] = array.array("B", bytes(n))
            return n
        dev_handle.control(bRequest, wValue)
        return len(data) if data is not None else 0

    def bulk_write(self, dev_handle, ep, intf, data, timeout):
        dev_handle.write(bytes(data))
        return len(data)

    def bulk_read(self, dev_handle, ep, intf, buff, timeout):
        got = dev_handle.read(len(buff))
        buff[: len(got)] = array.array("B", got)
        return len(got)


def install(monkeypatch, units: list[FakeFalcon]) -> FakeFalconBackend:
    """Make pyftdi enumerate ``units`` (and nothing else) through the fake backend."""
    from pyftdi.usbtools import UsbTools

    backend = FakeFalconBackend(units)
    monkeypatch.setattr(UsbTools, "_load_backend", classmethod(lambda cls: backend))
    monkeypatch.setattr(UsbTools, "UsbDevices", {})
    monkeypatch.setattr(UsbTools, "Devices", {})
    return backend
