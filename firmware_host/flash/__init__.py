"""The head MCU's flash: file-backed memory with power cuts, A/B slots, boot record.

Shared by the emulated application firmware (:mod:`firmware_host.head`) and the
simulated DFU bootloader (:mod:`firmware_host.dfu`), as on the real part.
"""
from .memory import FLASH_SIZE, PAGE_SIZE, Flash, PowerCut
from .store import SLOT_CAPACITY, FlashStore, Kind, SlotInfo, SlotState, StoreError

__all__ = ["Flash", "PowerCut", "PAGE_SIZE", "FLASH_SIZE", "FlashStore", "Kind", "SlotInfo", "SlotState",
           "StoreError", "SLOT_CAPACITY"]
