"""Decodes an MP4 with PyAV (FFmpeg's decoder), independently of grasp-gpu's encoder, for the tests.

    python3 tools/decode_video.py VIDEO.mp4 [--frame K --out FRAME.rgb]

Prints one JSON line: {"frames", "width", "height", "codec", "pix_fmt", "fps"}. With --frame, also
writes decoded frame K (0-based) as raw interleaved RGB24 bytes to --out.
"""
import argparse
import json

import av


def main():
    p = argparse.ArgumentParser()
    p.add_argument("video")
    p.add_argument("--frame", type=int)
    p.add_argument("--out")
    a = p.parse_args()
    with av.open(a.video) as c:
        s = c.streams.video[0]
        info = {"codec": s.codec_context.name, "pix_fmt": s.codec_context.pix_fmt, "width": s.codec_context.width, "height": s.codec_context.height, "fps": float(s.average_rate or 0)}
        n = 0
        for frame in c.decode(s):
            if n == a.frame:
                rgb = frame.reformat(format="rgb24")
                plane, row = rgb.planes[0], 3 * rgb.width
                data = bytes(plane)
                with open(a.out, "wb") as f:
                    f.write(b"".join(data[y * plane.line_size:y * plane.line_size + row] for y in range(rgb.height)))
            n += 1
    info["frames"] = n
    print(json.dumps(info))


if __name__ == "__main__":
    main()
