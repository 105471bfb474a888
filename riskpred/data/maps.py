"""Map rasters (scene frame, ``resolution`` px/m, x index first) and batched
rotated patch crops.

Raster channels (Trajectron++): VEHICLE = [max(lane, road_segment,
drivable_area), road_divider, lane_divider]; PEDESTRIAN = [walkway,
ped_crossing, max(lane, road_segment, drivable_area)]. ``raster[c, i, j]``
covers scene point (i / res, j / res).

Patch convention: ``patch[c, r, s]`` samples the raster at pixel
``centre + R(heading) @ (k_r (r - behind + 1/2) - 1/2, k_s (s - lateral_left + 1/2) - 1/2)``:
rows run from ``behind`` px behind the agent to ``ahead`` px ahead along its
heading, columns from ``lateral`` px to its right (s = 0) to its left. Bilinear,
zero outside. The stretch ``k`` (``patch_stretch``, 1.002 and 1.008 for the nuScenes
patch) is the original's: its warp normalises pixel coordinates for
``align_corners=True`` and samples with ``grid_sample``'s default ``False``.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import torch
import torch.nn.functional as F

MAP_LAYERS = ("lane", "road_segment", "drivable_area", "road_divider", "lane_divider", "ped_crossing", "walkway")


def _parts(geometry, kind: str) -> list:
    """The Polygon (kind 'Polygon') or LineString parts of any shapely geometry."""
    if geometry.is_empty:
        return []
    if geometry.geom_type == kind:
        return [geometry]
    if hasattr(geometry, "geoms"):
        return [p for g in geometry.geoms for p in _parts(g, kind)]
    return []


def _layer_mask(explorer, layer: str, patch_box: tuple, canvas: tuple[int, int]) -> np.ndarray:
    """One layer drawn as the devkit's map_geom_to_mask draws it (same transform,
    cv2.fillPoly of rounded polygon rings, cv2.polylines of width 2 for lines),
    but tolerant of clipped geometry that degenerates into lines or collections
    (devkit gotcha: a polygon touching the patch edge, a line leaving and re-entering)."""
    import cv2
    from shapely import affinity
    from shapely.geometry import box

    height, width = patch_box[2], patch_box[3]
    patch = box(-width / 2.0, -height / 2.0, width / 2.0, height / 2.0)
    sx, sy = canvas[1] / width, canvas[0] / height
    mask = np.zeros(canvas, np.uint8)
    polygonal = layer in explorer.map_api.non_geometric_polygon_layers
    for _, geoms in explorer.get_map_geom(patch_box, 0.0, [layer]):
        for geom in geoms:
            local = geom.intersection(patch)
            if local.is_empty:
                continue
            local = affinity.affine_transform(local, [1.0, 0.0, 0.0, 1.0, width / 2.0, height / 2.0])
            local = affinity.scale(local, xfact=sx, yfact=sy, origin=(0, 0))
            if polygonal:
                polys = _parts(local, "Polygon")
                rings = [np.array(p.exterior.coords).round().astype(np.int32) for p in polys]
                holes = [np.array(h.coords).round().astype(np.int32) for p in polys for h in p.interiors]
                if rings:
                    cv2.fillPoly(mask, rings, 1)
                if holes:
                    cv2.fillPoly(mask, holes, 0)
            else:
                for line in _parts(local, "LineString"):
                    cv2.polylines(mask, [np.asarray(line.coords, np.int32).reshape(-1, 2)], False, 1, 2)
    return mask


def rasterise_scene(nusc_map, box_min: np.ndarray, box_max: np.ndarray, resolution: float
                    ) -> tuple[np.ndarray, np.ndarray]:
    """Vehicle and pedestrian rasters [3, X, Y] uint8 (0/255) of the global box
    [box_min, box_max] (m) from the devkit explorer's geometry (works on custom
    maps, where ``get_map_mask`` refuses unknown map names)."""
    size = box_max - box_min  # [2] x (east), y (north) extent in m
    patch_box = (box_min[0] + 0.5 * size[0], box_min[1] + 0.5 * size[1], size[1], size[0])
    canvas = (int(round(resolution * size[1])), int(round(resolution * size[0])))  # rows = y, cols = x
    masks = [_layer_mask(nusc_map.explorer, layer, patch_box, canvas) for layer in MAP_LAYERS]
    layers = (np.stack(masks) > 0).astype(np.uint8) * 255  # [7, rows(y), cols(x)]
    layers = np.ascontiguousarray(layers.swapaxes(1, 2))  # [7, X, Y]
    road = layers[:3].max(axis=0)
    vehicle = np.stack([road, layers[3], layers[4]])
    pedestrian = np.stack([layers[6], layers[5], road])
    return vehicle, pedestrian


@dataclass
class MapAtlas:
    """All rasters of one node type in one flat buffer, for per-example gathers.

    ``pixels`` [P, C] uint8 (channels last, so one gather brings all channels);
    map k occupies rows ``offset[k] : offset[k] + X_k * Y_k`` (row-major over
    X, Y); maps without a raster have size 0.
    """

    pixels: torch.Tensor  # [P, C] uint8
    offset: torch.Tensor  # [K] long
    size_x: torch.Tensor  # [K] long
    size_y: torch.Tensor  # [K] long

    @classmethod
    def from_rasters(cls, rasters: list, channels: int = 3) -> "MapAtlas":
        sizes = [(0, 0) if r is None else r.shape[1:] for r in rasters]
        flat = [np.zeros((0, channels), np.uint8) if r is None else r.reshape(r.shape[0], -1).T for r in rasters]
        lengths = np.array([f.shape[0] for f in flat], dtype=np.int64)
        offsets = np.concatenate([[0], np.cumsum(lengths)[:-1]]) if len(flat) else np.zeros(0, np.int64)
        pixels = np.concatenate(flat, axis=0) if flat else np.zeros((0, channels), np.uint8)  # [P, C]
        return cls(torch.from_numpy(np.ascontiguousarray(pixels)), torch.as_tensor(offsets),
                   torch.as_tensor([s[0] for s in sizes], dtype=torch.long),
                   torch.as_tensor([s[1] for s in sizes], dtype=torch.long))


def patch_stretch(patch: tuple[int, int, int, int]) -> tuple[float, float]:
    """(forward, lateral) scale of the original's patch sampling grid. Its crop
    (``GeometricMap.get_cropped_maps_from_scene_map_batch``) rotates a window of
    2 ceil(sqrt 2 x lat) x 2 ceil(sqrt 2 x long) px (lat = 2 max(lateral), long =
    2 max(behind, ahead)) into a long x lat image; normalising both for
    ``align_corners=True`` and sampling with ``False`` scales each output axis by
    n / (n - 1) x (m - 1) / m (n: output size, m: the window's size along it) and
    shifts it by half a pixel."""
    lat_neg, behind, lat_pos, ahead = patch
    lat, long = 2 * max(lat_neg, lat_pos), 2 * max(behind, ahead)
    window_fwd, window_lat = 2 * math.ceil(math.sqrt(2) * lat), 2 * math.ceil(math.sqrt(2) * long)
    return (long / (long - 1) * (window_fwd - 1) / window_fwd, lat / (lat - 1) * (window_lat - 1) / window_lat)


def _patch_theta(centre_px: torch.Tensor, heading: torch.Tensor, patch: tuple[int, int, int, int]) -> torch.Tensor:
    """[B, 2, 3] float64: the affine map from ``affine_grid``'s normalised
    output coordinates (u over the S = 2 * lateral columns, v over the R =
    behind + ahead rows, align_corners=True) to raster pixels (x, y)."""
    lat_neg, behind, lat_pos, ahead = patch
    rows, cols = behind + ahead, lat_neg + lat_pos
    cos, sin = torch.cos(heading), torch.sin(heading)
    # (u, v) -> (forward, left) pixel offset -> rotated by the heading -> + centre:
    # fwd = fwd_scale v + fwd_shift, lat = lat_scale u + lat_shift; offset k (i + 1/2) - 1/2 of index i
    k_fwd, k_lat = patch_stretch(patch)
    fwd_scale, fwd_shift = k_fwd * (rows - 1) / 2.0, k_fwd * ((rows - 1) / 2.0 - behind + 0.5) - 0.5
    lat_scale, lat_shift = k_lat * (cols - 1) / 2.0, k_lat * ((cols - 1) / 2.0 - lat_neg + 0.5) - 0.5
    theta = torch.zeros(centre_px.shape[0], 2, 3, dtype=torch.float64, device=centre_px.device)
    theta[:, 0, 0] = -sin * lat_scale
    theta[:, 0, 1] = cos * fwd_scale
    theta[:, 0, 2] = centre_px[:, 0] + cos * fwd_shift - sin * lat_shift
    theta[:, 1, 0] = cos * lat_scale
    theta[:, 1, 1] = sin * fwd_scale
    theta[:, 1, 2] = centre_px[:, 1] + sin * fwd_shift + cos * lat_shift
    return theta


def patch_grid(centre_px: torch.Tensor, heading: torch.Tensor, patch: tuple[int, int, int, int]) -> torch.Tensor:
    """Sampling points [B, R, S, 2] (raster pixel coordinates x, y, float64)
    of rotated patches, built with ``affine_grid``: R = behind + ahead rows,
    S = 2 * lateral."""
    lat_neg, behind, lat_pos, ahead = patch
    theta = _patch_theta(centre_px.double(), heading.double(), patch)
    return F.affine_grid(theta, [theta.shape[0], 1, behind + ahead, lat_neg + lat_pos], align_corners=True)


def crop_patches(atlas: MapAtlas, map_index: torch.Tensor, centre_px: torch.Tensor, heading: torch.Tensor,
                 patch: tuple[int, int, int, int]) -> torch.Tensor:
    """Rotated patches [B, C, R, S] float in [0, 1] around ``centre_px`` [B, 2]
    (pixels of map ``map_index`` [B]) with ``heading`` [B] (rad, CCW from +x).

    One gather cuts an axis-aligned window around each rotated patch (any
    rotation fits), then ``grid_sample`` interpolates bilinearly inside it.
    The sampling grid is ``patch_grid``'s points in the window's normalised
    coordinates; the shift and scale into the window and the swap to
    grid_sample's (column, row) order are folded into the [B, 2, 3] affine
    matrix (float64), so the grid itself is made once, in float32, in window
    coordinates (|value| <= 1; about 1e-5 px from the float64 points)."""
    lat_neg, behind, lat_pos, ahead = patch
    rows, cols = behind + ahead, lat_neg + lat_pos
    device = atlas.pixels.device
    centre_px, heading = centre_px.double().to(device), heading.double().to(device)
    batch = centre_px.shape[0]
    theta = _patch_theta(centre_px, heading, patch)  # normalised patch -> raster pixels (x, y)
    # window of side W around the patch's middle: half-diagonal + 1 px for the bilinear neighbour
    side = int(math.ceil(math.hypot(rows, cols))) + 4
    mid_fwd, mid_lat = (rows - 1) / 2.0 - behind, (cols - 1) / 2.0 - lat_neg
    cos, sin = torch.cos(heading), torch.sin(heading)
    mid = centre_px + torch.stack([cos * mid_fwd - sin * mid_lat, sin * mid_fwd + cos * mid_lat], dim=-1)  # [B, 2]
    origin = torch.floor(mid).long() - side // 2  # [B, 2] window's first pixel
    span = torch.arange(side, device=device)
    wx = origin[:, :1] + span  # [B, W] raster x of window rows
    wy = origin[:, 1:] + span  # [B, W] raster y of window columns
    size_x = atlas.size_x[map_index].view(batch, 1)
    size_y = atlas.size_y[map_index].view(batch, 1)
    in_x, in_y = (wx >= 0) & (wx < size_x), (wy >= 0) & (wy < size_y)  # [B, W]
    row_start = atlas.offset[map_index].view(batch, 1) + wx * size_y  # [B, W] flat index of raster row wx, y = 0
    channels = atlas.pixels.shape[1]
    # Rasters extend 50 m beyond every agent, so windows usually lie inside.
    # Then each window row is W consecutive pixels of the buffer: one gather of
    # whole rows from a sliding view of it (row i = pixels i .. i + W - 1, no
    # copy) brings the same bytes as a gather pixel by pixel, with one index
    # per row instead of per pixel (``bench/bench_city_train.py --work build``).
    if bool(in_x.all() and in_y.all()):
        runs = atlas.pixels.view(-1).unfold(0, side * channels, channels)  # [P - W + 1, W * C]
        window = runs.index_select(0, (row_start + wy[:, :1]).view(-1)).view(batch, side, side, channels)
    else:  # pixel by pixel, those outside the raster zero
        inside = in_x[:, :, None] & in_y[:, None, :]  # [B, W, W]
        flat = torch.where(inside, row_start[:, :, None] + wy[:, None, :], 0)
        window = atlas.pixels.index_select(0, flat.view(-1)).view(batch, side, side, channels)  # [B, W, W, C]
        window = window * inside[..., None]
    window = window.permute(0, 3, 1, 2).float()  # [B, C, W, W]
    # raster pixel p -> window coordinate (p - origin) * 2 / (W - 1) - 1, rows
    # swapped: grid_sample wants (column = y, row = x)
    scale = 2.0 / (side - 1)
    local = theta.flip(1) * scale
    local[:, :, 2] -= origin.flip(-1).double() * scale + 1.0
    local = local.float()
    # affine_grid(local) (align_corners=True) written out as one broadcast sum:
    # grid[b, r, s] = local[b] @ (u_s, v_r, 1), u and v evenly from -1 to 1
    u = torch.linspace(-1.0, 1.0, cols, device=device)
    v = torch.linspace(-1.0, 1.0, rows, device=device)
    grid = (local[:, None, None, :, 0] * u[None, None, :, None]
            + (local[:, None, None, :, 1] * v[None, :, None, None] + local[:, None, None, :, 2]))  # [B, R, S, 2]
    out = F.grid_sample(window, grid, mode="bilinear", padding_mode="zeros", align_corners=True)  # [B, C, R, S]
    return out.div_(255.0)
