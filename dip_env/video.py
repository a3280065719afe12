"""MP4 videos of episodes (imageio with its bundled ffmpeg)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

__all__ = ["write_mp4", "record_episode"]


def write_mp4(frames, path, fps: float) -> Path:
    """Write RGB frames to an H.264 MP4 file.

    Parameters
    ----------
    frames : iterable of ndarray, each (H, W, 3) uint8
        The frames, all of one size.
    path : str or Path
        Output file; parent directories are created.
    fps : float
        Frames per second.

    Returns
    -------
    Path
        The written file.

    Raises
    ------
    ValueError
        For a non-positive fps, no frames, or frames of another shape or dtype.
    """
    import imageio.v2 as imageio

    fps = float(fps)
    if not fps > 0.0:
        raise ValueError(f"fps must be positive, got {fps}")
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    shape = None
    count = 0
    # macro_block_size=1 keeps odd frame sizes as they are instead of resizing them.
    with imageio.get_writer(path, fps=fps, codec="libx264", macro_block_size=1,
                            pixelformat="yuv420p", format="FFMPEG") as writer:
        for frame in frames:
            frame = np.asarray(frame)
            if frame.ndim != 3 or frame.shape[2] != 3 or frame.dtype != np.uint8:
                raise ValueError(f"frames must be (H, W, 3) uint8, got {frame.shape} {frame.dtype}")
            if shape is None:
                shape = frame.shape
            elif frame.shape != shape:
                raise ValueError(f"all frames must have shape {shape}, got {frame.shape}")
            writer.append_data(frame)
            count += 1
    if count == 0:
        path.unlink(missing_ok=True)
        raise ValueError("no frames to write")
    return path


def record_episode(env, policy_fn, path, *, fps: float | None = None, seed: int | None = None,
                   max_steps: int | None = None) -> dict:
    """Run one episode with ``policy_fn`` and write it as an MP4.

    Parameters
    ----------
    env : gymnasium.Env
        Created with ``render_mode="rgb_array"``.
    policy_fn : callable
        ``policy_fn(observation, info) -> action``; ``info["state"]`` holds the
        true state for model-based controllers.
    path : str or Path
        Output MP4 file.
    fps : float, optional
        Frames per second; default the environment's ``metadata["render_fps"]``
        (real time).
    seed : int, optional
        Passed to ``env.reset``.
    max_steps : int, optional
        Stop after this many steps even if the episode goes on.

    Returns
    -------
    dict
        ``path`` (Path), ``steps`` (int), ``return`` (float, sum of rewards),
        ``terminated`` and ``truncated`` (bool).
    """
    if getattr(env, "render_mode", None) != "rgb_array":
        raise ValueError(f"env must be made with render_mode='rgb_array', "
                         f"got {getattr(env, 'render_mode', None)!r}")
    fps = env.metadata.get("render_fps", 30) if fps is None else fps
    obs, info = env.reset(seed=seed)
    frames = [env.render()]
    total, steps = 0.0, 0
    terminated = truncated = False
    while not (terminated or truncated) and (max_steps is None or steps < max_steps):
        obs, reward, terminated, truncated, info = env.step(policy_fn(obs, info))
        frames.append(env.render())
        total += float(reward)
        steps += 1
    written = write_mp4(frames, path, fps)
    return {"path": written, "steps": steps, "return": total,
            "terminated": bool(terminated), "truncated": bool(truncated)}
