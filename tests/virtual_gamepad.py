"""SDL virtual joysticks, driven through the SDL library that pygame ships (ctypes).

pygame sees them exactly as a plugged-in pad: JOYDEVICEADDED, button/axis/hat events with
the device's instance id, JOYDEVICEREMOVED on detach.
"""

from __future__ import annotations

import ctypes
import glob
import os

import pygame

SDL_JOYSTICK_TYPE_GAMECONTROLLER = 1


def _sdl() -> ctypes.CDLL:
    libs = os.path.join(os.path.dirname(pygame.__file__), os.pardir, "pygame.libs")
    path = sorted(glob.glob(os.path.join(libs, "libSDL2-2*.so*")))[0]
    lib = ctypes.CDLL(path)
    lib.SDL_JoystickOpen.restype = ctypes.c_void_p
    lib.SDL_JoystickSetVirtualButton.argtypes = [ctypes.c_void_p, ctypes.c_int, ctypes.c_uint8]
    lib.SDL_JoystickSetVirtualAxis.argtypes = [ctypes.c_void_p, ctypes.c_int, ctypes.c_int16]
    lib.SDL_JoystickSetVirtualHat.argtypes = [ctypes.c_void_p, ctypes.c_int, ctypes.c_uint8]
    lib.SDL_JoystickClose.argtypes = [ctypes.c_void_p]
    return lib


_HATS = {(0, 0): 0x00, (0, 1): 0x01, (1, 0): 0x02, (0, -1): 0x04, (-1, 0): 0x08}


class VirtualGamepad:
    """A virtual Xbox-like pad: 6 axes, 11 buttons, 1 hat."""

    def __init__(self) -> None:
        self._sdl = _sdl()
        self.device_index = self._sdl.SDL_JoystickAttachVirtual(
            SDL_JOYSTICK_TYPE_GAMECONTROLLER, 6, 11, 1
        )
        assert self.device_index >= 0, "SDL refused a virtual joystick"
        self._handle = self._sdl.SDL_JoystickOpen(self.device_index)

    def button(self, index: int, down: bool) -> None:
        self._sdl.SDL_JoystickSetVirtualButton(self._handle, index, 1 if down else 0)
        self._sdl.SDL_JoystickUpdate()

    def axis(self, index: int, value: float) -> None:
        raw = max(-32768, min(32767, round(value * 32767)))
        self._sdl.SDL_JoystickSetVirtualAxis(self._handle, index, raw)
        self._sdl.SDL_JoystickUpdate()

    def hat(self, direction: tuple[int, int]) -> None:
        self._sdl.SDL_JoystickSetVirtualHat(self._handle, 0, _HATS[direction])
        self._sdl.SDL_JoystickUpdate()

    def detach(self) -> None:
        self._sdl.SDL_JoystickClose(self._handle)
        self._sdl.SDL_JoystickDetachVirtual(self.device_index)
        self._sdl.SDL_JoystickUpdate()
