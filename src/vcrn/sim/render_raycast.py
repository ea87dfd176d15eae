"""Ray-cast backend: trimesh + embreex, for machines without a GL context (slow, exact depth).

It reproduces the GL backend's image formation step by step: one ray per pixel centre, the first
hit's triangle, light gain and backscatter evaluated at the triangle's vertices and interpolated
with the hit's barycentric coordinates (as GL interpolates its varyings), the seabed albedo from
``SeabedTexture.albedo`` at the hit point, the painted colour on objects, then
``water.post_process``.
"""

from __future__ import annotations

import numpy as np
import trimesh
from trimesh.ray.ray_pyembree import RayMeshIntersector

from vcrn.core.camera import StereoCamera
from vcrn.sim.render import StereoRender, check_pose
from vcrn.sim.scene import Scene
from vcrn.sim.water import WaterModel, post_process, vertex_light


class RaycastRenderer:
    """Renders stereo pairs of a scene by ray casting; see the module docstring."""

    def __init__(
        self,
        scene: Scene,
        camera: StereoCamera,
        water: WaterModel,
        T_left_right: np.ndarray,
        seed: int = 0,
    ) -> None:
        self.scene = scene
        self.camera = camera
        self.T_left_right = T_left_right  # the right camera's pose in the left camera frame
        self.water = water
        self.seed = seed
        seabed_v = scene.seabed_vertices()
        seabed_n = scene.seabed_normals.reshape(-1, 3).astype(np.float64)
        seabed_f = np.vstack([t for t, _, _ in scene.seabed_tiles()])
        tris, normals, colours = scene.object_triangles()
        obj_f = len(seabed_v) + np.arange(3 * len(tris)).reshape(-1, 3)
        self.vertices = np.vstack([seabed_v, tris.reshape(-1, 3)])
        self.normals = np.vstack([seabed_n, np.repeat(normals, 3, axis=0)])
        self.faces = np.vstack([seabed_f, obj_f]).astype(np.int64)
        self.n_seabed_faces = len(seabed_f)
        self.colours = colours
        mesh = trimesh.Trimesh(self.vertices, self.faces, process=False, validate=False)
        self.intersector = RayMeshIntersector(mesh)
        u, v = np.meshgrid(np.arange(camera.width, dtype=float), np.arange(camera.height, dtype=float))
        self.rays_cam = np.stack(
            [(u - camera.cx) / camera.fx, (v - camera.cy) / camera.fy, np.ones_like(u)], axis=-1
        ).reshape(-1, 3)

    def _view(
        self, T_sps_view: np.ndarray, T_sps_cam: np.ndarray, camera_index: int, frame_index: int
    ) -> tuple[np.ndarray, np.ndarray]:
        """One camera's image (H, W, 3) uint8 and z-depth (H, W) float32."""
        cam = self.camera
        centre = T_sps_view[:3, 3]
        directions = self.rays_cam @ T_sps_view[:3, :3].T
        origins = np.broadcast_to(centre, directions.shape)
        face, ray = self.intersector.intersects_id(origins, directions, multiple_hits=False)
        tri = self.faces[face]
        a, b, c = (self.vertices[tri[:, k]] for k in range(3))
        d = directions[ray]
        n = np.cross(b - a, c - a)
        t = np.einsum("ij,ij->i", n, a - centre) / np.einsum("ij,ij->i", n, d)
        p = centre + t[:, None] * d  # exact hit on the triangle's plane; z-depth = t (ray z = 1)
        bary = trimesh.triangles.points_to_barycentric(np.stack([a, b, c], axis=1), p)
        used, inverse = np.unique(tri, return_inverse=True)
        gain_v, back_v = vertex_light(self.water, self.vertices[used], self.normals[used], T_sps_cam, centre)
        inverse = inverse.reshape(tri.shape)
        gain = np.einsum("ik,ikc->ic", bary, gain_v[inverse])
        back = np.einsum("ik,ikc->ic", bary, back_v[inverse])
        albedo = np.empty((len(face), 3))
        on_seabed = face < self.n_seabed_faces
        albedo[on_seabed] = self.scene.texture.albedo(p[on_seabed, 0], p[on_seabed, 1])
        colour = self.colours[face[~on_seabed] - self.n_seabed_faces]
        tinted = colour[:, 0] < 0  # objects.textured: the silted seabed texture times the tint
        colour[tinted] *= -self.scene.texture.silted(p[~on_seabed][tinted, 0], p[~on_seabed][tinted, 1])
        albedo[~on_seabed] = colour
        radiance = np.tile(np.asarray(self.water.veiling_light, dtype=float), (cam.height * cam.width, 1))
        radiance[ray] = albedo * gain + back
        z = np.full(cam.height * cam.width, np.inf)
        z[ray] = t
        image = post_process(
            self.water, radiance.reshape(cam.height, cam.width, 3), cam, camera_index, self.seed, frame_index
        )
        return image, z.reshape(cam.height, cam.width).astype(np.float32)

    def render(self, T_sps_cam: np.ndarray, frame_index: int = 0) -> StereoRender:
        """Render the left and right images and the left z-depth."""
        T_sps_cam = check_pose(T_sps_cam)
        left, depth = self._view(T_sps_cam, T_sps_cam, 0, frame_index)
        right, _ = self._view(T_sps_cam @ self.T_left_right, T_sps_cam, 1, frame_index)
        return StereoRender(left, right, depth)

    def close(self) -> None:
        """Nothing to release (kept for the Renderer interface)."""
