"""The energy at grasp poses and its first derivative, written out by hand for sampling.

The sampler needs, at every update, the energy of each grasp in every context (part-guided
sampling reads the whole cloud P and the region P_t) and the gradient of the one context that
steers it (the larger energy, for part guidance). Autograd through
:meth:`~cgdf.model.energy.GraspEnergyModel.energy_at` differentiates every context, the ones
that do not steer included (their gradient is zero), and keeps every activation of all grasps
alive at once, far beyond the CPU's caches. :func:`energy_and_gradient` computes the same
function and the same first derivative:

- block by block of grasps (at most ``chunk_rows`` rows of query points × contexts at a time),
  so a block's activations stay in cache from its forward pass to its backward pass;
- backward through the steering context only (a gather of its rows), half the backward work
  with two contexts;
- with the layers that read the input (the first and the skip layer) applied as one matmul to
  the latent columns and one to the columns every context shares (position and time).

It runs without autograd (no graph is built) and supports the tri-plane (``cgdf``) and global
(``se3diff``) encoders with either energy scaling. Values and gradients match autograd's up to
float rounding (tested). Under ``torch.autocast`` the matmuls run in the autocast dtype (the
grasp geometry, the layer norm and the plane reads' gradient stay in the model's dtype) and the
results come back in the model's dtype.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F

from cgdf.model.noise import sigma
from cgdf.model.planes import PLANES

CHUNK_ROWS = 4096
"""Rows (query points × contexts) per block, at most: a block's activations (128 floats a row
for the small model, 2 MB a layer) stay in the last-level cache between its forward and
backward passes, and a block is large enough that per-op overhead does not dominate (1024,
2048, 4096 and 8192 rows compared in docs/speed.md)."""

_silu_backward = torch.ops.aten.silu_backward
_grid_backward = torch.ops.aten.grid_sampler_2d_backward


@torch.no_grad()
def energy_and_gradient(model, latent, centers: torch.Tensor, rotations: torch.Tensor,
                        k: torch.Tensor, steer: int | None = None, *,
                        chunk_rows: int = CHUNK_ROWS):
    """Energies ``(C·B, G)`` of grasps ``centers (B, G, 3)``, ``rotations (B, G, 3, 3)`` at times
    ``k (B, G)`` in each of the ``C`` contexts of ``latent`` (batch ``C·B``, context-major, one
    frame center, as :meth:`~cgdf.model.energy.GraspEnergyModel.energy_at`), the steering context
    of each grasp ``(B, G)`` (``steer``, or the one of largest energy when ``None``), and the
    steering energy's gradient with respect to the grasp center ``(B, G, 3)`` (per metre) and to
    a rotation ``ω`` applied as ``R ← (I + [ω]×) R`` about the grasp center ``(B, G, 3)``."""
    b, g = centers.shape[:2]
    rows = latent.features.shape[0]
    if rows % b or k.shape != (b, g) or rotations.shape != (b, g, 3, 3):
        raise ValueError(f"energy_and_gradient: latent batch {rows}, centers "
                         f"{tuple(centers.shape)}, rotations {tuple(rotations.shape)} and times "
                         f"{tuple(k.shape)} do not match")
    contexts = rows // b
    if steer is not None and not 0 <= steer < contexts:
        raise ValueError(f"steer: context {steer} of {contexts}")
    center = latent.center[:b]
    if contexts > 1 and not torch.equal(latent.center, center.repeat(contexts, 1)):
        raise ValueError("energy_and_gradient: contexts must share one frame center")
    if chunk_rows < 1:
        raise ValueError(f"chunk_rows must be >= 1, got {chunk_rows}")
    net = _Net(model, latent, contexts, b)
    q = model.config.n_points
    blocks = -(-g * q * contexts // chunk_rows)
    per_chunk = -(-g // blocks)  # grasps per block, the blocks of one size
    energy = centers.new_empty(contexts, b, g)
    chosen = torch.empty(b, g, dtype=torch.long, device=centers.device)
    grad_c, grad_w = centers.new_empty(b, g, 3), centers.new_empty(b, g, 3)
    for i in range(b):
        for s in range(0, g, per_chunk):
            part = slice(s, min(g, s + per_chunk))
            e, pick, gc, gw = net.block(i, centers[i, part], rotations[i, part], k[i, part],
                                        steer)
            energy[:, i, part], chosen[i, part] = e.t(), pick
            grad_c[i, part], grad_w[i, part] = gc, gw
    return energy.view(contexts * b, g), chosen, grad_c, grad_w


class _Net:
    """The model's weights, arranged once per call for :meth:`block`."""

    def __init__(self, model, latent, contexts: int, b: int) -> None:
        mlp, c = model.mlp, model.config
        self.model, self.contexts, self.q = model, contexts, c.n_points
        self.dtype = model.query_offsets.dtype  # the model's own: results come back in it
        self.half = c.plane_half_extent
        self.sigma_scaled = c.energy_scaling == "sigma"
        self.mlp = mlp
        self.lat_dim = mlp.latent_dim
        h = mlp.layers[0].weight.shape[0]
        self.hidden = h
        inputs = [(0, mlp.layers[0])] + [(h, mlp.layers[mlp.skip_at])] * (mlp.skip_at > 0)
        # The input-reading layers' latent and shared (position, time) columns, side by side.
        self.w_lat = torch.cat([layer.weight[:, off:off + self.lat_dim] for off, layer in inputs])
        self.w_rest = torch.cat([layer.weight[:, off + self.lat_dim:] for off, layer in inputs])
        self.b_rest = torch.cat([layer.bias for _, layer in inputs])
        self.w_in_back = torch.cat([layer.weight[:, off:] for off, layer in inputs])
        self.reads = len(inputs)
        self.grid = latent.features.ndim == 5
        feats = latent.features.view(contexts, b, *latent.features.shape[1:])
        if self.grid:
            # Contexts as channels: one bilinear read per plane serves all of them.
            self.planes = [[feats[:, i, p].reshape(-1, *feats.shape[-2:]).unsqueeze(0)
                            for p in range(3)] for i in range(b)]
        else:
            self.codes = [feats[:, i].reshape(contexts, -1, 3) for i in range(b)]
        self.center = latent.center[:b]

    def _latent(self, i: int, coords: torch.Tensor):
        """Latent features ``(C, n, L)`` at ``coords (n, 3)`` (network units), and what the
        backward needs."""
        n = coords.shape[0]
        if self.grid:
            out, grids = 0, []
            for p, (a, b) in enumerate(PLANES):
                # Plane cell [x, y] is row x, column y; grid_sample reads (column, row) pairs.
                grid = torch.stack([coords[:, b], coords[:, a]], dim=-1).view(1, 1, n, 2)
                grids.append(grid)
                out = out + F.grid_sample(self.planes[i][p], grid, mode="bilinear",
                                          padding_mode="border", align_corners=False)
            return out.view(self.contexts, self.lat_dim, n).transpose(1, 2), grids
        z = self.codes[i]  # (C, c, 3)
        cdim = z.shape[1]
        gram = z @ z.transpose(1, 2)
        iu = torch.triu_indices(cdim, cdim, device=z.device)
        pairs = gram[:, iu[0], iu[1]]  # (C, c(c+1)/2)
        dots = torch.einsum("cdj,nj->cnd", z, coords)
        return torch.cat([dots, pairs.unsqueeze(1).expand(-1, n, -1)], dim=-1), None

    def _latent_backward(self, i: int, grids, grad: torch.Tensor, flat: torch.Tensor,
                         pick: torch.Tensor):
        """Gradient w.r.t. the coordinates ``(n, 3)`` of the latent read, given its gradient
        ``grad (n, L)`` at rows ``flat`` of the context-major ``(C·n, L)`` read (each point's
        steering context ``pick (n,)``)."""
        n = grad.shape[0]
        if not self.grid:
            z = self.codes[i][pick]  # (n, c, 3)
            cdim = z.shape[1]
            return torch.einsum("nd,ndj->nj", grad[:, :cdim], z)
        per_context = grad.to(self.dtype)
        if self.contexts > 1:  # the other contexts' rows get no gradient
            per_context = per_context.new_zeros(self.contexts * n, grad.shape[1])
            per_context.index_copy_(0, flat, grad.to(self.dtype))
        go = per_context.view(self.contexts, n, -1).transpose(1, 2).reshape(1, -1, 1, n)
        out = go.new_zeros(n, 3)
        for p, (a, b) in enumerate(PLANES):
            _, g_grid = _grid_backward(go, self.planes[i][p], grids[p], 0, 1, False,
                                       [False, True])
            g_grid = g_grid.view(n, 2)
            out[:, b] += g_grid[:, 0]
            out[:, a] += g_grid[:, 1]
        return out

    def block(self, i: int, centers: torch.Tensor, rotations: torch.Tensor, k: torch.Tensor,
              steer: int | None):
        """Energies ``(n, C)``, steering contexts ``(n,)`` and the gradients w.r.t. centers and
        rotations ``(n, 3)`` of ``n`` grasps of batch row ``i``.

        Rows of the activations are context-major: ``(C·n·Q, H)``, context ``c``'s rows of query
        points at ``c·n·Q …``."""
        mlp, model = self.mlp, self.model
        n, q, nc, h = centers.shape[0], self.q, self.contexts, self.hidden
        m = n * q
        with torch.autocast(centers.device.type, enabled=False):  # geometry in full precision
            rq = rotations.to(self.dtype) @ model.query_offsets.t()  # (n, 3, Q)
        points = centers.unsqueeze(-1) + rq
        coords = ((points.transpose(1, 2).reshape(m, 3) - self.center[i])
                  / self.half).contiguous()
        lat, grids = self._latent(i, coords)  # (C, nQ, L)
        pos_lin = mlp.pos[0]
        pos_pre = F.linear(coords, pos_lin.weight, pos_lin.bias)
        embed = F.silu(pos_pre).view(n, q, -1) + mlp.time(k).unsqueeze(1)
        rest = torch.cat([embed.view(m, -1), coords.to(embed.dtype)], dim=-1)
        # The input-reading layers: the shared columns once, the latent ones per context.
        shared = F.linear(rest, self.w_rest, self.b_rest)  # (nQ, reads·H)
        lat_part = F.linear(lat.reshape(nc * m, -1), self.w_lat).view(nc, m, -1)
        reads = lat_part.add_(shared).view(nc * m, -1)  # (C·nQ, reads·H)
        ys, x = [], None
        for j, layer in enumerate(mlp.layers):
            if j == 0:
                y = reads[:, :h] if self.reads > 1 else reads
            elif j == mlp.skip_at:
                y = torch.addmm(reads[:, h:], x, layer.weight[:, :h].t())
            else:
                y = F.linear(x, layer.weight, layer.bias)
            ys.append(y)
            x = F.silu(y)
        # (P, C·nQ) then transposed: MKL is slow at matrices 7 wide.
        out = torch.addmm(mlp.out.bias.unsqueeze(1), mlp.out.weight, x.t()).t()  # (C·nQ, P)
        head_in = out.reshape(nc, n, -1)
        lin1, norm, _, lin2 = model.head
        h1 = F.linear(head_in, lin1.weight, lin1.bias).to(self.dtype)  # (C, n, D)
        h2 = F.layer_norm(h1, norm.normalized_shape, norm.weight, norm.bias, norm.eps)
        e = F.linear(F.silu(h2), lin2.weight, lin2.bias).to(self.dtype).squeeze(-1).t()
        scale = 1 / sigma(k).unsqueeze(-1) if self.sigma_scaled else None
        if scale is not None:
            e = e * scale
        if steer is None:
            pick = e.argmax(dim=1)
        else:
            pick = torch.full((n,), steer, dtype=torch.long, device=e.device)

        # Head: e = w2 · silu(LN(W1 · head_in + b1)) + b2, at the steering context.
        grasp_rows = pick * n + torch.arange(n, device=e.device)
        g_h2 = lin2.weight[0].to(self.dtype).expand(n, -1)
        if scale is not None:
            g_h2 = g_h2 * scale
        g_h2 = _silu_backward(g_h2, h2.view(nc * n, -1).index_select(0, grasp_rows))
        g_h1 = _layer_norm_backward(g_h2, h1.view(nc * n, -1).index_select(0, grasp_rows), norm)
        g_head_in = F.linear(g_h1, lin1.weight.t())  # (n, Q·P)
        g_x = F.linear(g_head_in.view(m, -1), mlp.out.weight.t())  # (nQ, H)
        point_pick = pick.repeat_interleave(q)
        flat = point_pick * m + torch.arange(m, device=e.device)
        g_reads = [None] * self.reads
        for j in range(len(mlp.layers) - 1, -1, -1):
            y = ys[j] if nc == 1 else ys[j].index_select(0, flat)
            g_y = _silu_backward(g_x.to(y.dtype), y)
            layer = mlp.layers[j]
            if j == 0:
                g_reads[0] = g_y
                break
            if j == mlp.skip_at:
                g_reads[1] = g_y
                g_x = F.linear(g_y, layer.weight[:, :h].t())
            else:
                g_x = F.linear(g_y, layer.weight.t())
        g_in = F.linear(g_reads[0], self.w_in_back[:h].t())  # (nQ, L + E + 3)
        if self.reads > 1:
            g_in = g_in.addmm_(g_reads[1].to(g_in.dtype), self.w_in_back[h:].to(g_in.dtype))
        g_lat, g_rest = g_in[:, :self.lat_dim], g_in[:, self.lat_dim:]
        e_dim = pos_pre.shape[-1]
        g_coords = (g_rest[:, e_dim:] + F.linear(_silu_backward(g_rest[:, :e_dim], pos_pre),
                                                 pos_lin.weight.t())).to(self.dtype)
        g_coords = g_coords + self._latent_backward(i, grids, g_lat, flat, point_pick)
        g_points = (g_coords / self.half).view(n, q, 3)
        grad_c = g_points.sum(dim=1)
        grad_w = torch.linalg.cross(rq.transpose(1, 2), g_points, dim=-1).sum(dim=1)
        return e, pick, grad_c, grad_w


def _layer_norm_backward(grad: torch.Tensor, x: torch.Tensor, norm) -> torch.Tensor:
    """Gradient w.r.t. the input ``x (n, D)`` of a LayerNorm over the last dimension."""
    mean = x.mean(-1, keepdim=True)
    inv = torch.rsqrt(x.var(-1, unbiased=False, keepdim=True) + norm.eps)
    xhat = (x - mean) * inv
    gx = grad * norm.weight
    return inv * (gx - gx.mean(-1, keepdim=True) - xhat * (gx * xhat).mean(-1, keepdim=True))
