"""``mlvq decode FILE.mlvq -o OUT.btfc``: the reconstructed resampled tensor."""
from __future__ import annotations

import numpy as np
from tqdm import tqdm

from btfcore import parameterization as param
from btfcore.codebooks import MLVQ, decode_texels
from btfcore.container import BTF, BTFWriter, container_shape
from btfcore.errors import ConfigError
from btfcore.mlvq_format import read_mlvq

#: Texels decoded per step: 64 texels are about 10 MB of float32 output plus the decoder's index arrays.
CHUNK_TEXELS = 64


def decode_to_btfc(m: MLVQ, out_path, *, dtype: str = "float32", chunk: int = CHUNK_TEXELS,
                   source: str | None = None, progress: bool = True) -> BTF:
    """Decode every texel of ``m`` into a ``resampled`` ``.btfc`` container, streamed in texel chunks.

    Parameters
    ----------
    m : MLVQ
    out_path : str or os.PathLike
        Written atomically (:class:`btfcore.container.BTFWriter`): an
        interrupted decode leaves nothing under this name.
    dtype : {"float32", "float16"}
    chunk : int
        Texels per decoding step.
    source : str, optional
        Recorded in the container's metadata.
    progress : bool
        Show a tqdm bar (texels per second and time left).

    Returns
    -------
    BTF
        The written container, opened read-only.
    """
    if dtype not in ("float32", "float16"):
        raise ConfigError(f"--dtype: expected float32 or float16, found {dtype!r}")
    if chunk < 1:
        raise ConfigError(f"--chunk: expected a positive texel count, found {chunk}")
    shape = container_shape("resampled", m.height, m.width)
    # A zero-stride stand-in: BTFWriter only reads the template's shape and dtype.
    template = BTF(data=np.broadcast_to(np.zeros((), dtype=dtype), shape), kind="resampled", hdr=m.hdr,
                   metadata={"decoded_from": source, "mlvq": m.metadata, "scheme": m.scheme,
                             "colour_model": m.colour_model})
    n = m.n_texels
    with BTFWriter(out_path, template) as out:
        flat = out.data.reshape(n, *param.GRID_SHAPE, 3)
        with tqdm(total=n, unit="texel", desc="decode", disable=not progress) as bar:
            for t0 in range(0, n, chunk):
                t1 = min(n, t0 + chunk)
                flat[t0:t1] = decode_texels(m, np.arange(t0, t1))
                bar.update(t1 - t0)
        del flat
    return out.btf


def run(args) -> int:
    m = read_mlvq(args.input)
    btf = decode_to_btfc(m, args.output, dtype=args.dtype, chunk=args.chunk, source=str(args.input),
                         progress=not args.quiet)
    if not args.quiet:
        print(f"{args.output}: resampled {btf.height} x {btf.width} texels, {btf.data.dtype}")
    return 0


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "decode", help="reconstruct the resampled tensor of a .mlvq file",
        description="Decode every texel of a .mlvq file onto the 16 x 7 x 11 x 11 grid and write it as a "
                    "'resampled' .btfc container (the same kind `mlvq resample` writes).")
    p.add_argument("input", metavar="FILE.mlvq")
    p.add_argument("-o", "--output", required=True, metavar="OUT.btfc")
    p.add_argument("--dtype", default="float32", choices=("float32", "float16"),
                   help="value type of the container (default float32)")
    p.add_argument("--chunk", type=int, default=CHUNK_TEXELS, help="texels decoded per step (default %(default)s)")
    p.add_argument("-q", "--quiet", action="store_true", help="no progress bar or summary")
    p.set_defaults(func=run)
