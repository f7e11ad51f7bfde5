#!/usr/bin/env python3
"""Writes the seed inputs of the file fuzz targets into fuzz/seeds/ (the wire seeds are the
golden vectors, written by schemas' tests). Standard library only; run from anywhere."""
import pathlib, re, struct, zlib, wave, io

here = pathlib.Path(__file__).resolve().parent
repo = here.parent
seeds = here / "seeds"

def put(target, name, data):
    folder = seeds / target
    folder.mkdir(parents=True, exist_ok=True)
    (folder / name).write_bytes(data)

def png(width, height, rows, colour_type, bit_depth=8):
    """rows: bytes per row (without the filter byte)."""
    raw = b"".join(b"\0" + row for row in rows)
    def chunk(kind, body):
        return struct.pack(">I", len(body)) + kind + body + struct.pack(">I", zlib.crc32(kind + body))
    header = struct.pack(">IIBBBBB", width, height, bit_depth, colour_type, 0, 0, 0)
    return b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", header) + chunk(b"IDAT", zlib.compress(raw)) + chunk(b"IEND", b"")

def pgm(width, height, values):
    return b"P5 %d %d 255\n" % (width, height) + bytes(values)

# map_server maps: YAML, NUL, the picture (named `picture`).
grey = [0, 254, 205, 100, 50, 255] * 4
yaml = b"image: picture\nresolution: 0.05\norigin: [-1.0, -2.0, 0.0]\nnegate: 0\noccupied_thresh: 0.65\nfree_thresh: 0.196\n"
put("map_file", "trinary_pgm", yaml + b"\0" + pgm(6, 4, grey))
put("map_file", "scale_png_alpha", yaml.replace(b"negate: 0\n", b"mode: scale\nnegate: false\n") + b"\0"
    + png(3, 2, [bytes([0, 255, 128, 200, 255, 255]), bytes([30, 10, 90, 255, 254, 0])], 4))
put("map_file", "raw_grey_png", yaml.replace(b"negate: 0\n", b"mode: raw\n") + b"\0" + png(4, 2, [bytes([0, 50, 100, 255]), bytes([1, 2, 3, 4])], 0))
put("map_file", "rgb_png", yaml + b"\0" + png(2, 2, [bytes([0, 0, 0, 255, 255, 255]), bytes([10, 200, 30, 205, 205, 205])], 2))

# Sim worlds: each shipped world's YAML pointed at `picture`, NUL, its PNG.
for world in sorted((repo / "worlds").glob("*.yaml")):
    text = world.read_text()
    image = re.search(r"^image:\s*(\S+)", text, re.M).group(1)
    text = re.sub(r"^image:.*$", "image: picture", text, flags=re.M)
    put("world_file", world.stem, text.encode() + b"\0" + (world.parent / image).read_bytes())

# Recordings: stereo 16-bit, mono 24-bit, stereo float, and one cut short.
def wav(channels, width, rate, frames):
    out = io.BytesIO()
    with wave.open(out, "wb") as w:
        w.setnchannels(channels); w.setsampwidth(width); w.setframerate(rate)
        w.writeframes(bytes((i * 37) % 256 for i in range(frames * channels * width)))
    return out.getvalue()
put("audio_file", "stereo16", wav(2, 2, 44100, 64))
put("audio_file", "mono24", wav(1, 3, 48000, 32))
put("audio_file", "cut_short", wav(2, 2, 44100, 64)[:-30])
samples = struct.pack("<16f", *[0.1 * i for i in range(16)])
fmt = struct.pack("<HHIIHH", 3, 2, 44100, 44100 * 8, 8, 32)
body = b"WAVE" + b"fmt " + struct.pack("<I", len(fmt)) + fmt + b"data" + struct.pack("<I", len(samples)) + samples
put("audio_file", "stereo_float", b"RIFF" + struct.pack("<I", len(body)) + body)
put("audio_file", "flac_magic", b"fLaC\0\0\0\x22" + bytes(34))

# Deployment profiles: the shipped ones.
for profile in sorted((repo / "deploy").glob("*.toml")):
    put("profile", profile.stem, profile.read_bytes())
print("seeds written to", seeds)
