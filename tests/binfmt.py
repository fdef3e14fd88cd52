"""What a shared library exports and needs, read from the file itself (no toolchain needed).

* :func:`pe_exports` and :func:`pe_imports`: the names in the export directory and the DLLs of
  the import directory of a PE32+ DLL (Windows);
* :func:`macho_exports` and :func:`macho_dylibs`: the names in the export trie
  (``LC_DYLD_INFO[_ONLY]`` or ``LC_DYLD_EXPORTS_TRIE``) of a 64-bit Mach-O dylib, without the
  leading underscore, and the libraries it loads (``LC_LOAD_DYLIB``);
* :func:`elf_exports` and :func:`elf_needed`: the defined global dynamic symbols and the
  ``DT_NEEDED`` entries of a 64-bit little-endian ELF shared object (Linux);
* :func:`exports`: by the file's magic.

Each raises ``ValueError`` on a file that is not of its format.
"""

from __future__ import annotations

import struct
from pathlib import Path

__all__ = ["pe_exports", "pe_imports", "macho_exports", "macho_dylibs", "elf_exports",
           "elf_needed", "exports"]


def _cstring(data: bytes, at: int) -> str:
    end = data.index(b"\0", at)
    return data[at:end].decode("ascii")


# ------------------------------------------------------------------------------------- PE


def _pe_directory(data: bytes, entry: int):
    """(file offset of data directory ``entry`` or None, RVA -> file offset)."""
    if data[:2] != b"MZ":
        raise ValueError("not a PE file (no MZ header)")
    (pe,) = struct.unpack_from("<I", data, 0x3C)
    if data[pe:pe + 4] != b"PE\0\0":
        raise ValueError("not a PE file (no PE signature)")
    coff = pe + 4
    _machine, n_sections = struct.unpack_from("<HH", data, coff)
    (opt_size,) = struct.unpack_from("<H", data, coff + 16)
    opt = coff + 20
    (magic,) = struct.unpack_from("<H", data, opt)
    if magic != 0x20B:
        raise ValueError(f"not a PE32+ image (optional header magic {magic:#x})")
    (n_dirs,) = struct.unpack_from("<I", data, opt + 108)
    rva = struct.unpack_from("<I", data, opt + 112 + 8 * entry)[0] if n_dirs > entry else 0
    sections = []
    for i in range(n_sections):
        s = opt + opt_size + 40 * i
        vsize, vaddr, raw_size, raw_ptr = struct.unpack_from("<IIII", data, s + 8)
        sections.append((vaddr, max(vsize, raw_size), raw_ptr))

    def offset(rva: int) -> int:
        for vaddr, size, raw in sections:
            if vaddr <= rva < vaddr + size:
                return rva - vaddr + raw
        raise ValueError(f"RVA {rva:#x} is in no section")

    return (offset(rva) if rva else None), offset


def pe_exports(data: bytes) -> set[str]:
    """Exported names of a PE32+ image."""
    d, offset = _pe_directory(data, 0)
    if d is None:
        return set()
    (n_names,) = struct.unpack_from("<I", data, d + 24)
    (names_rva,) = struct.unpack_from("<I", data, d + 32)
    names = set()
    for i in range(n_names):
        (name_rva,) = struct.unpack_from("<I", data, offset(names_rva) + 4 * i)
        names.add(_cstring(data, offset(name_rva)))
    return names


def pe_imports(data: bytes) -> list[str]:
    """The DLLs of the import directory of a PE32+ image, in order."""
    d, offset = _pe_directory(data, 1)
    dlls: list[str] = []
    while d is not None:
        fields = struct.unpack_from("<IIIII", data, d)  # one import descriptor
        if not any(fields):
            break
        dlls.append(_cstring(data, offset(fields[3])))
        d += 20
    return dlls


# --------------------------------------------------------------------------------- Mach-O

_LC_DYLD_INFO, _LC_DYLD_INFO_ONLY, _LC_DYLD_EXPORTS_TRIE = 0x22, 0x80000022, 0x80000033


def _uleb(data: bytes, at: int) -> tuple[int, int]:
    value = shift = 0
    while True:
        byte = data[at]
        at += 1
        value |= (byte & 0x7F) << shift
        shift += 7
        if byte < 0x80:
            return value, at


def _trie(data: bytes, start: int, end: int) -> set[str]:
    names: set[str] = set()
    todo = [(start, "")]
    seen = set()
    while todo:
        node, prefix = todo.pop()
        if node in seen or not start <= node < end:
            raise ValueError("corrupt export trie")
        seen.add(node)
        size, at = _uleb(data, node)
        if size:
            names.add(prefix)
        at += size
        n_children = data[at]
        at += 1
        for _ in range(n_children):
            edge_end = data.index(b"\0", at)
            edge = data[at:edge_end].decode("ascii")
            child, at = _uleb(data, edge_end + 1)
            todo.append((start + child, prefix + edge))
    return names


def macho_exports(data: bytes) -> set[str]:
    """Exported names of a 64-bit little-endian Mach-O file (C names: no leading ``_``)."""
    (magic,) = struct.unpack_from("<I", data, 0)
    if magic != 0xFEEDFACF:
        raise ValueError(f"not a 64-bit Mach-O file (magic {magic:#x})")
    _cpu, _sub, _filetype, ncmds, _sizeofcmds, _flags, _res = struct.unpack_from("<iiIIIII",
                                                                                 data, 4)
    at = 32
    for _ in range(ncmds):
        cmd, size = struct.unpack_from("<II", data, at)
        if cmd in (_LC_DYLD_INFO, _LC_DYLD_INFO_ONLY):
            off, length = struct.unpack_from("<II", data, at + 40)  # export_off, export_size
            if length:
                return {n[1:] if n.startswith("_") else n for n in _trie(data, off, off + length)}
        elif cmd == _LC_DYLD_EXPORTS_TRIE:
            off, length = struct.unpack_from("<II", data, at + 8)
            return {n[1:] if n.startswith("_") else n for n in _trie(data, off, off + length)}
        at += size
    return set()


_LC_LOAD_DYLIB = 0xC


def macho_dylibs(data: bytes) -> list[str]:
    """The libraries a 64-bit Mach-O file loads (``LC_LOAD_DYLIB``), in order."""
    (magic,) = struct.unpack_from("<I", data, 0)
    if magic != 0xFEEDFACF:
        raise ValueError(f"not a 64-bit Mach-O file (magic {magic:#x})")
    (ncmds,) = struct.unpack_from("<I", data, 16)
    at, libs = 32, []
    for _ in range(ncmds):
        cmd, size = struct.unpack_from("<II", data, at)
        if cmd == _LC_LOAD_DYLIB:
            (name_offset,) = struct.unpack_from("<I", data, at + 8)
            libs.append(_cstring(data, at + name_offset))
        at += size
    return libs


# ------------------------------------------------------------------------------------ ELF

_DT_NEEDED, _DT_STRTAB = 1, 5
_SHT_DYNSYM, _SHT_DYNAMIC = 11, 6


def _elf_sections(data: bytes) -> list[tuple[int, int, int, int, int]]:
    if data[:4] != b"\x7fELF" or data[4] != 2 or data[5] != 1:
        raise ValueError("not a 64-bit little-endian ELF file")
    (shoff,) = struct.unpack_from("<Q", data, 0x28)
    shentsize, shnum = struct.unpack_from("<HH", data, 0x3A)
    out = []
    for i in range(shnum):
        s = shoff + i * shentsize
        _name, typ, _flags, _addr, off, size, link = struct.unpack_from("<IIQQQQI", data, s)
        (entsize,) = struct.unpack_from("<Q", data, s + 0x38)
        out.append((typ, off, size, link, entsize))
    return out


def elf_exports(data: bytes) -> set[str]:
    """Defined global (or weak) dynamic symbols of an ELF shared object."""
    sections = _elf_sections(data)
    names = set()
    for typ, off, size, link, entsize in sections:
        if typ != _SHT_DYNSYM:
            continue
        strtab = sections[link][1]
        for at in range(off, off + size, entsize or 24):
            st_name, st_info, _other, st_shndx = struct.unpack_from("<IBBH", data, at)
            bind = st_info >> 4
            if st_shndx != 0 and bind in (1, 2) and st_name:
                names.add(_cstring(data, strtab + st_name))
    return names


def elf_needed(data: bytes) -> list[str]:
    """The ``DT_NEEDED`` libraries of an ELF shared object, in order."""
    sections = _elf_sections(data)
    needed = []
    for typ, off, size, link, _entsize in sections:
        if typ != _SHT_DYNAMIC:
            continue
        strtab = sections[link][1]
        for at in range(off, off + size, 16):
            tag, value = struct.unpack_from("<qQ", data, at)
            if tag == _DT_NEEDED:
                needed.append(_cstring(data, strtab + value))
            if tag == 0:
                break
    return needed


def exports(path: Path) -> set[str]:
    """Exported names of the shared library ``path`` (PE, Mach-O or ELF, by its magic)."""
    data = Path(path).read_bytes()
    if data[:2] == b"MZ":
        return pe_exports(data)
    if data[:4] == b"\xcf\xfa\xed\xfe":
        return macho_exports(data)
    return elf_exports(data)
