r"""The manifold interface: a Riemannian core every model implements, and the hooks that the
graph search, the layers and the optimisers ask.

- :class:`Manifold` is the **Riemannian core** (geoopt's ``manifolds/base.py`` list): the point
  and tangent checks, ``expmap`` / ``logmap`` (general and at the origin), ``dist`` / ``cdist`` /
  ``dist0``, the metric (``inner``, ``norm``), parallel transport (``transp``, ``transp0``,
  ``transp0back``), the projections onto the manifold (``project``) and onto a tangent space
  (``proju``), ``egrad2rgrad``, the weighted midpoint, ``origin``, random points and tangent
  vectors, and the derived moves ``retr``, ``retr_transp``, ``expmap_transp``.
- **Hooks.** Everything :mod:`hypergeo.graph`, :mod:`hypergeo.nn` and :mod:`hypergeo.optim`
  need from a geometry is a method here, with a generic default built from the core; a model
  overrides a hook only where it has a faster or more accurate form (the ball's fused
  kernels). A layer asks; the manifold answers — nothing outside :mod:`hypergeo.manifolds`
  looks at a model's type. The hooks: the Euclidean features of points
  (:meth:`~Manifold.ambient_dim`, :meth:`~Manifold.expmap0_features`,
  :meth:`~Manifold.logmap0_features`), the linear map and its bias step
  (:meth:`~Manifold.linear`, :meth:`~Manifold.bias_step`), the aggregation of neighbourhoods
  (:meth:`~Manifold.neighbourhood_midpoint`), the hyperplanes of multinomial logistic
  regression (:meth:`~Manifold.mlr_logits`), the scales of a concatenation
  (:meth:`~Manifold.concat_scales`), the optimisers' step (:meth:`~Manifold.row_step`) and
  the kNN search's ranking (:meth:`~Manifold.neighbour_ranking`).
- :class:`GyrovectorSpace` is the **mixin of the gyrovector operations** (Möbius addition,
  scalar and matrix multiplication, gyration, the conformal factor and the Klein maps) of the
  conformal models: the ball, the projected sphere and (with flat meaning) Euclidean space.
- :class:`CurvedManifold` owns a curvature magnitude ``c`` (fixed, or learnable through
  softplus); :class:`HyperbolicManifold` is the one of curvature ``-c``.

A new model is one functional module (keyword-only ``c``, its checks declared with
:mod:`hypergeo.manifolds.signature`) and one class deriving from :class:`CurvedManifold` (and
any mixin it supports), whose methods forward to the functions.
"""

from __future__ import annotations

import math
from abc import ABC, abstractmethod
from collections.abc import Callable, Hashable, Sequence
from typing import TYPE_CHECKING, ClassVar, Literal, NamedTuple

import torch
import torch.nn.functional as F
from torch import Tensor, nn

from . import validation as V
from .curvature import check_curvature, curvature_floor, inverse_softplus
from .signature import POINT, Model, method, tangent

if TYPE_CHECKING:
    from .neighbourhoods import Neighbourhoods
    from .ranking import NeighbourRanking

__all__ = [
    "CurvedManifold",
    "GyrovectorSpace",
    "HyperbolicManifold",
    "Manifold",
    "RowStep",
    "curvature_floor",
    "inverse_softplus",
]


def _size(size: tuple) -> tuple[int, ...]:
    """``origin(2, 3)`` and ``origin((2, 3))`` alike (torch's ``zeros`` convention)."""
    if len(size) == 1 and isinstance(size[0], tuple | list | torch.Size):
        size = tuple(size[0])
    if not size or not all(isinstance(n, int) and n >= 0 for n in size):
        raise ValueError(f"size must be non-negative integers (..., D), got {size!r}")
    return tuple(size)


def _log_beta_half(n: int) -> float:
    """``log B(n/2, 1/2)``."""
    return math.lgamma(n / 2) + math.lgamma(0.5) - math.lgamma((n + 1) / 2)


class RowStep(NamedTuple):
    """How the Riemannian optimisers step a parameter of a manifold (:meth:`Manifold.row_step`).

    ``kind``: ``"euclidean"`` (a plain tensor: torch's own Adam / SGD, per-coordinate second
    moments), ``"fused"`` (the model's fused per-row kernels ``adam_rows`` / ``sgd_rows`` with
    curvature ``c``; parameters with the same ``key`` may be stepped in one call) or
    ``"generic"`` (the manifold's own ``egrad2rgrad``, ``inner``, ``expmap`` / ``retr`` and
    ``transp``, one tensor at a time).
    """

    kind: Literal["euclidean", "fused", "generic"]
    c: float | Tensor | None = None
    key: Hashable = None
    adam_rows: Callable[..., None] | None = None
    sgd_rows: Callable[..., None] | None = None


class Manifold(nn.Module, ABC):
    """The Riemannian core of a model of a constant-curvature space, and the hooks layers ask.

    Concrete manifolds: :class:`~hypergeo.PoincareBall` (curvature ``-c``, points ``(..., D)``),
    :class:`~hypergeo.Lorentz` (curvature ``-c``, points ``(..., D+1)``, time coordinate first),
    :class:`~hypergeo.SphereProjection` (curvature ``+c``, points ``(..., D)``) and
    :class:`~hypergeo.Euclidean` (flat). Layers take ``manifold=`` and call these methods,
    so swapping the object switches a layer between geometries. Points and tangent vectors are
    ``(..., n)`` (``n`` the model's ambient size), the manifold axis last.

    Abstract: ``expmap``, ``logmap``, ``expmap0``, ``logmap0``, ``dist``, ``cdist``, ``inner``,
    ``norm``, ``transp``, ``transp0``, ``egrad2rgrad``, ``project``, ``proju``, ``origin``,
    ``einstein_midpoint``. Derived (overridable): the checks (from the class's :attr:`model`),
    ``dist0``, ``transp0back``, ``retr``, ``retr_transp``, ``expmap_transp``,
    ``random_normal``, ``random_tangent`` and every hook.
    """

    #: The model's checks (:class:`hypergeo.manifolds.signature.Model`): shape, points,
    #: tangents, curvature. ``check_point`` & co. and every declared method use it.
    model: ClassVar[Model] = Model()
    #: ``True`` for flat space, where the maps are identities and midpoints are means.
    #: (Informative only: the library asks the hooks, never this flag.)
    is_flat: bool = False

    # --- checks --------------------------------------------------------------------------

    def curvature(self, like: Tensor | None = None) -> Tensor | None:
        """The curvature magnitude ``c`` as a tensor of ``like``'s dtype and device (the
        default dtype without ``like``); ``None`` in flat space."""
        return None

    def check_point(self, x: Tensor, name: str = "x") -> Tensor:
        """Raise ``ValueError`` naming ``name`` unless ``x: (..., n)`` holds finite points of
        the manifold (up to rounding); return ``x``. Runs even when value checks are off."""
        self.model.shape(x, name)
        self.model.point(x, name, self.curvature(x))
        return x

    def check_vector(self, u: Tensor, name: str = "u") -> Tensor:
        """Raise ``ValueError`` naming ``name`` unless ``u: (..., n)`` is a finite floating
        tensor (an ambient vector); return ``u``. Runs even when value checks are off."""
        self.model.shape(u, name)
        self.model.vector(u, name)
        return u

    def check_tangent(self, x: Tensor, u: Tensor, name: str = "u", at: str = "x") -> Tensor:
        """Raise ``ValueError`` naming ``name`` unless ``u`` is a finite tangent vector at the
        points ``x`` (``(..., n)`` each, broadcast); return ``u``. On the ball and in flat space
        every finite vector is tangent; the hyperboloid checks ``<x, u>_L = 0`` to rounding."""
        self.model.shape(u, name)
        self.model.tangent(x, u, name, at, self.curvature(u))
        return u

    # --- the Riemannian core -------------------------------------------------------------

    @abstractmethod
    def expmap(self, x: Tensor, u: Tensor) -> Tensor:
        """Exponential map ``exp_x(u)``; ``x, u: (..., n) -> (..., n)``."""

    @abstractmethod
    def logmap(self, x: Tensor, y: Tensor) -> Tensor:
        """Logarithmic map ``log_x(y)``; ``x, y: (..., n) -> (..., n)``."""

    @abstractmethod
    def expmap0(self, u: Tensor) -> Tensor:
        """Exponential map at the origin; ``u: (..., n) -> (..., n)``."""

    @abstractmethod
    def logmap0(self, y: Tensor) -> Tensor:
        """Logarithmic map at the origin; ``y: (..., n) -> (..., n)``."""

    @abstractmethod
    def dist(self, x: Tensor, y: Tensor, keepdim: bool = False) -> Tensor:
        """Geodesic distance; ``x, y: (..., n) -> (...)``."""

    @abstractmethod
    def cdist(self, x: Tensor, y: Tensor) -> Tensor:
        """Distances ``D_ij = d(x_i, y_j)``; ``(..., N, n), (..., M, n) -> (..., N, M)``."""

    @abstractmethod
    def inner(self, x: Tensor, u: Tensor, v: Tensor, keepdim: bool = False) -> Tensor:
        """Riemannian inner product ``<u, v>_x``; ``(..., n) -> (...)``."""

    @abstractmethod
    def norm(self, x: Tensor, u: Tensor, keepdim: bool = False) -> Tensor:
        """Riemannian norm ``|u|_x``; ``(..., n) -> (...)``."""

    @abstractmethod
    def transp(self, x: Tensor, y: Tensor, v: Tensor) -> Tensor:
        """Parallel transport of ``v`` from ``x`` to ``y``; ``(..., n) -> (..., n)``."""

    @abstractmethod
    def transp0(self, y: Tensor, u: Tensor) -> Tensor:
        """Parallel transport of ``u`` from the origin to ``y``; ``(..., n) -> (..., n)``."""

    @abstractmethod
    def egrad2rgrad(self, x: Tensor, g: Tensor) -> Tensor:
        """Riemannian gradient from a Euclidean one; ``(..., n) -> (..., n)``."""

    @abstractmethod
    def project(self, x: Tensor) -> Tensor:
        """Project onto the manifold (geoopt's ``projx``); ``x: (..., n) -> (..., n)``."""

    @abstractmethod
    def proju(self, x: Tensor, v: Tensor) -> Tensor:
        """Project an ambient vector onto the tangent space at ``x``; ``(..., n) -> (..., n)``."""

    @abstractmethod
    def origin(
        self, *size: int, dtype: torch.dtype | None = None, device: torch.device | None = None
    ) -> Tensor:
        """The origin (base point of ``expmap0``) broadcast to ``size = (..., n)``."""

    @abstractmethod
    def einstein_midpoint(
        self, x: Tensor, weights: Tensor | None = None, *, dim: int = -2, keepdim: bool = False
    ) -> Tensor:
        """Weighted midpoint over ``dim``; ``x: (..., N, n) -> (..., n)``. The same point in
        every hyperbolic model (the Einstein midpoint of the ball is the Lorentzian
        centroid)."""

    # --- derived, with generic defaults --------------------------------------------------

    @method(x=POINT)
    def dist0(self, x: Tensor, keepdim: bool = False) -> Tensor:
        """Distance to the origin; ``x: (..., n) -> (...)``."""
        with V.trusted():
            return self.dist(self.origin(x.shape, dtype=x.dtype, device=x.device), x, keepdim)

    @method(x=POINT, u=tangent("x"))
    def transp0back(self, x: Tensor, u: Tensor) -> Tensor:
        """Parallel transport of ``u`` from ``x`` to the origin; ``(..., n) -> (..., n)``."""
        with V.trusted():
            return self.transp(x, self.origin(x.shape, dtype=x.dtype, device=x.device), u)

    @method(x=POINT, u=tangent("x"))
    def retr(self, x: Tensor, u: Tensor) -> Tensor:
        """First-order retraction ``project(x + u)`` (geoopt's ``retr`` on the ball; on the
        hyperboloid: keep ``x_1: + u_1:``, recompute the time coordinate)."""
        with V.trusted():
            return self.project(x + u)

    @method(x=POINT, u=tangent("x"), v=tangent("x"))
    def retr_transp(self, x: Tensor, u: Tensor, v: Tensor) -> tuple[Tensor, Tensor]:
        """``y = retr(x, u)`` and ``v`` transported ``x -> y`` (the optimisers' move)."""
        with V.trusted():
            y = self.retr(x, u)
            return y, self.transp(x, y, v)

    @method(x=POINT, u=tangent("x"), v=tangent("x"))
    def expmap_transp(self, x: Tensor, u: Tensor, v: Tensor) -> tuple[Tensor, Tensor]:
        """``y = expmap(x, u)`` and ``v`` transported ``x -> y``."""
        with V.trusted():
            y = self.expmap(x, u)
            return y, self.transp(x, y, v)

    # --- features: Euclidean coordinates of tangent vectors at the origin ------------------

    def ambient_dim(self, dim: int) -> int:
        """The size ``n`` of the points of a ``dim``-dimensional space in this model: ``dim``
        on the ball and in flat space, ``dim + 1`` on the hyperboloid. Layers are sized by
        ``dim`` and take points ``(..., ambient_dim(dim))``."""
        return dim

    def expmap0_features(self, v: Tensor) -> Tensor:
        """Points from Euclidean features: ``exp_0`` of the tangent vector at the origin with
        coordinates ``v: (..., D)`` ``-> (..., ambient_dim(D))`` (``expmap0`` itself on the
        ball and in flat space; the hyperboloid pads the zero time coordinate)."""
        return self.expmap0(v)

    def logmap0_features(self, x: Tensor) -> Tensor:
        """Euclidean features of points, the inverse of :meth:`expmap0_features`:
        ``x: (..., ambient_dim(D)) -> (..., D)``."""
        return self.logmap0(x)

    def orthonormal_at_origin(self, g: Tensor) -> Tensor:
        """Gaussian ``g: (..., n)`` as a tangent vector at the origin with i.i.d. unit
        coordinates in an orthonormal basis of the metric (flat at the origin by default);
        :meth:`random_normal` and :meth:`random_tangent` draw through it."""
        return g

    # --- hooks of the layers (generic defaults from the core) -----------------------------

    def bias_step(self, u: Tensor, bias: Tensor | None, log: bool = False) -> Tensor:
        r"""The bias step of a linear layer: ``y = exp_h(P_{0 -> h}(log_0 b))`` with
        ``h = exp_0(u)``, from Euclidean features ``u: (..., D)`` and a bias point ``b:
        (ambient_dim(D),)`` (projected onto the manifold first, so it stays valid when a
        learnable curvature moves), ``-> (..., ambient_dim(D))`` points, or with ``log`` their
        features ``log_0 y: (..., D)``. On the ball it is Möbius addition ``exp_0(u) (+) b``
        (Ganea et al. 2018); ``bias=None`` gives ``exp_0(u)`` (``u`` with ``log``).
        The default chains the core maps; models override it with a closed form."""
        if bias is None:
            return u if log else self.expmap0_features(u)
        with V.trusted():
            b = self.project(bias)
            h = self.expmap0_features(u)
            y = self.expmap(h, self.transp0(h, self.logmap0(b).expand_as(h)))
            return self.logmap0_features(y) if log else y

    def linear(self, x: Tensor, weight: Tensor, bias: Tensor | None = None) -> Tensor:
        r"""The Möbius linear map ``W (x) x (+) b = bias_step(W log_0 x, b)``: ``x: (...,
        ambient_dim(D_in))`` points, ``weight: (D_out, D_in)`` acting on the Euclidean
        features, ``bias`` a point ``(ambient_dim(D_out),)`` or ``None`` ``-> (...,
        ambient_dim(D_out))`` points (Ganea et al., NeurIPS 2018; the tangent-at-origin form of
        HGCN on the hyperboloid). ``nn.Linear`` in flat space."""
        with V.trusted():
            return self.bias_step(F.linear(self.logmap0_features(x), weight), bias)

    def neighbourhood_midpoint(self, x: Tensor, nb: Neighbourhoods) -> Tensor:
        """The weighted midpoint (:meth:`einstein_midpoint`) of every neighbourhood of ``nb``
        (:class:`hypergeo.manifolds.neighbourhoods.Neighbourhoods`: dense neighbour lists or
        a PyG edge list, with optional weights) over the points ``x: (..., M, n)`` ``-> (...,
        N, n)``; the origin for an empty or zero-weight neighbourhood. The default gathers
        the padded neighbourhoods; models override it with sums over per-point factors."""
        xg, w = nb.padded(x)
        with V.trusted():
            return self.einstein_midpoint(xg, w, dim=-2)

    def mlr_logits(self, x: Tensor, p: Tensor, a: Tensor) -> Tensor:
        r"""Multinomial logistic regression logits ``zeta_k(x) = 2 |a_k| d_signed(x, H_k)``
        (Ganea et al. 2018): ``H_k`` the hyperplane through the point ``p_k`` with normal the
        tangent vector at the origin with features ``a_k`` transported to ``p_k``. ``x: (...,
        n)``, ``p: (K, n)``, ``a: (K, D)`` ``-> (..., K)``. The default raises
        ``NotImplementedError``: a model without hyperplanes has no MLR."""
        raise NotImplementedError(
            f"{type(self).__name__} has no hyperplanes for multinomial logistic regression "
            "(its mlr_logits hook is not implemented)"
        )

    def concat_scales(self, dims: Sequence[int]) -> list[float]:
        r"""The factors of a concatenation of points of dimensions ``dims`` (the features
        ``r_i log_0 x_i`` are concatenated and mapped back): the beta-concatenation's
        ``B(n/2, 1/2) / B(n_i/2, 1/2)``, ``n = sum n_i`` (Shimizu et al., HNN++, ICLR 2021),
        which keep the expected norm of the concatenated tangent; ``1`` in flat space."""
        n = sum(dims)
        return [math.exp(_log_beta_half(n) - _log_beta_half(d)) for d in dims]

    def point_from_spatial(self, xs: Tensor) -> Tensor:
        """The point of a hyperboloid model with spatial coordinates ``xs: (..., D)`` (the time
        coordinate computed from them) ``-> (..., D + 1)``, what HyboNet's fully hyperbolic
        layers (:class:`~hypergeo.nn.LorentzLinear`) build their outputs with. The default
        raises ``NotImplementedError``: the model has no time coordinate."""
        raise NotImplementedError(
            f"{type(self).__name__} has no time coordinate: its points are not read from a "
            "spatial part (point_from_spatial is the hyperboloid's)"
        )

    def from_curvature(self, x: Tensor, c: Tensor | float) -> Tensor:
        """The point of this manifold at the distance from the origin and in the direction that
        ``x`` has in this model of curvature magnitude ``c``: ``exp_0(log_0^{(c)} x)``, ``(...,
        n) -> (..., n)``. How the optimisers keep a parameter valid when a learnable curvature
        moves (its relative place is kept, where a projection would clamp it to the new
        boundary). The default (flat space, a fixed model) returns ``x``."""
        return x

    def transp_from_curvature(self, x: Tensor, y: Tensor, v: Tensor, c: Tensor | float) -> Tensor:
        """The tangent vector ``v`` at ``x`` of this model at curvature magnitude ``c``, carried
        to ``y = from_curvature(x, c)``: parallel transport to the origin at ``c``, then from the
        origin to ``y`` at this manifold's curvature, ``(..., n) -> (..., n)``. How the
        optimisers carry their moments when a learnable curvature moves (the Riemannian length
        and the angle to the radial direction are kept). The default returns ``v``."""
        return v

    def step_bound(self, y: Tensor) -> Tensor:
        """Where an optimiser step may land: ``y`` itself by default; the hyperboloid brings
        points beyond its optimisers' largest radius back to it (``docs/optim.md``)."""
        return y

    def row_step(self) -> RowStep:
        """How :class:`~hypergeo.optim.RiemannianAdam` / ``RiemannianSGD`` step a parameter of
        this manifold (:class:`RowStep`): the generic Riemannian path by default."""
        return RowStep("generic")

    def neighbour_ranking(self, like: Tensor) -> NeighbourRanking | None:
        """The model's kNN ranking (:mod:`hypergeo.manifolds.ranking`) for points like
        ``like``, which :func:`hypergeo.knn`, ``knn_indices``, ``knn_graph`` and every dynamic
        graph search through; ``None`` (the default): the model has no geodesic kNN."""
        return None

    # --- random points and vectors -------------------------------------------------------

    def random_normal(
        self,
        *size: int,
        std: float = 1.0,
        dtype: torch.dtype | None = None,
        device: torch.device | None = None,
        generator: torch.Generator | None = None,
    ) -> Tensor:
        """Random points ``exp_0(v)``, ``v ~ N(0, std^2 I)`` in an orthonormal basis of the
        tangent space at the origin (the wrapped normal); ``-> size = (..., n)``. The geodesic
        distance of a point to the origin is ``std |N(0, I_D)|`` in every model."""
        size = _size(size)
        g = torch.randn(size, generator=generator, dtype=dtype, device=device)
        return self.expmap0(std * self.orthonormal_at_origin(g))

    @method(x=POINT)
    def random_tangent(
        self, x: Tensor, std: float = 1.0, generator: torch.Generator | None = None
    ) -> Tensor:
        """Random tangent vectors at ``x: (..., n)``, i.i.d. ``N(0, std^2)`` coordinates in an
        orthonormal basis of the metric at ``x`` (a Gaussian at the origin, transported)."""
        g = torch.randn(x.shape, generator=generator, dtype=x.dtype, device=x.device)
        with V.trusted():
            return self.transp0(x, std * self.orthonormal_at_origin(g))


class GyrovectorSpace(ABC):
    """Mixin: the gyrovector operations of the conformal models (Ungar 2008).

    :class:`~hypergeo.PoincareBall` implements them with curvature ``-c``,
    :class:`~hypergeo.SphereProjection` with ``+c``, :class:`~hypergeo.Euclidean` with flat
    meaning (``mobius_add = +``, ...). The hyperboloid (:class:`~hypergeo.Lorentz`) has no
    gyrovector structure in its coordinates. Layers do not need these (they ask the hooks of
    :class:`Manifold`); they are the models' own algebra, for users.
    """

    @abstractmethod
    def mobius_add(self, x: Tensor, y: Tensor) -> Tensor:
        """Gyro-addition ``x (+) y``; ``x, y: (..., D) -> (..., D)``."""

    @abstractmethod
    def mobius_scalar_mul(self, r: Tensor | float, x: Tensor) -> Tensor:
        """Scalar multiplication ``r (x) x``; ``x: (..., D) -> (..., D)``."""

    @abstractmethod
    def mobius_matvec(self, M: Tensor, x: Tensor) -> Tensor:
        """Matrix-vector product ``M (x) x``; ``M: (out, in)``, ``x: (..., in) -> (..., out)``."""

    @abstractmethod
    def lambda_x(self, x: Tensor, keepdim: bool = False) -> Tensor:
        """Conformal factor of the metric; ``x: (..., D) -> (...)``."""

    @abstractmethod
    def gyration(self, u: Tensor, v: Tensor, w: Tensor) -> Tensor:
        """Gyration ``gyr[u, v] w``; ``(..., D) -> (..., D)``."""


class CurvedManifold(Manifold):
    """A model of constant curvature ``-c`` (hyperbolic) or ``+c`` (spherical) that owns the
    magnitude ``c > 0``, fixed or learnable.

    Args:
        c: positive curvature magnitude. Default 1.
        learnable: make ``c`` a trainable parameter, stored as ``softplus(raw_c)`` with
            ``raw_c`` initialised by the inverse softplus, so ``.c`` equals ``c`` at start,
            floored at :func:`~hypergeo.manifolds.curvature.curvature_floor` of the dtype
            (``16 sqrt(finfo.tiny)``: 1.7e-18 in float32, where softplus itself underflows to 0
            below ``raw_c = -104``), so it stays positive, and every op finite, under any
            finite update. Gradients are softplus' above the floor, 0 on it. A non-finite
            ``raw_c`` (a diverged run) makes every op raise a ``ValueError`` naming ``c``.

    A fixed curvature is kept as a Python float and cast to each input's dtype, so float64
    inputs see ``c`` exactly; a learnable one follows the module's dtype and device.
    """

    def __init__(self, c: float | Tensor = 1.0, learnable: bool = False) -> None:
        super().__init__()
        check_curvature(c, space=self.model.space, sign=self.model.sign)
        value = float(c)
        self.learnable = bool(learnable)
        if self.learnable:
            floor = curvature_floor(torch.get_default_dtype())
            if value < floor:
                raise ValueError(
                    f"c must be at least {floor:.3g} for a learnable curvature (its floor in "
                    f"{torch.get_default_dtype()}, where every op stays finite), got {value!r}"
                )
            self.raw_c = nn.Parameter(torch.tensor(inverse_softplus(value)))
            self._fixed_c: float | None = None
        else:
            self.register_parameter("raw_c", None)
            self._fixed_c = value

    @property
    def c(self) -> Tensor:
        """The curvature magnitude ``c > 0`` as a tensor (differentiable if learnable)."""
        return self.curvature()

    def curvature(self, like: Tensor | None = None) -> Tensor:
        """``c`` as a 0-d tensor of ``like``'s dtype and device (the default dtype, or the
        parameter's, without ``like``); differentiable in the raw parameter if learnable."""
        if self.raw_c is not None:
            c = self._learned_c(self.raw_c)
            if like is None:
                return c
            # a narrower dtype than raw_c's may round the floor of raw_c's dtype to 0
            c = c.to(dtype=like.dtype, device=like.device)
            return c.clamp_min(curvature_floor(like.dtype))
        if like is None:
            return torch.tensor(self._fixed_c, dtype=torch.get_default_dtype())
        return torch.tensor(self._fixed_c, dtype=like.dtype, device=like.device)

    def _learned_c(self, raw: Tensor) -> Tensor:
        """``softplus(raw)`` floored at :func:`curvature_floor` of ``raw``'s dtype; while value
        checks are on, a ``ValueError`` naming ``c`` if ``raw`` is not finite."""
        if V.active() and not bool(torch.isfinite(raw.detach())):
            raise ValueError(
                f"c must be finite and > 0 ({self.model.space} of curvature {self.model.sign}c), "
                f"got a learnable curvature whose raw parameter raw_c = softplus^-1(c) is "
                f"{float(raw.detach())}: the updates of c diverged (lower the learning rate of "
                "raw_c, or clip its gradient)"
            )
        return F.softplus(raw).clamp_min(curvature_floor(raw.dtype))

    @property
    def fixed_c(self) -> float | None:
        """``c`` as a Python float when it is fixed (not learnable), else ``None``."""
        return self._fixed_c

    def _fused_row_step(
        self, adam_rows: Callable[..., None], sgd_rows: Callable[..., None]
    ) -> RowStep:
        """The :class:`RowStep` of a model's fused per-row kernels: ``c`` a Python float when
        fixed (cast by each op to the rows' dtype; the float is also the batching key), else
        the detached parameter (keyed by this manifold)."""
        if self.learnable:
            c: float | Tensor = self.curvature().detach()
            key: Hashable = id(self)
        else:
            c = key = float(self.fixed_c)  # type: ignore[arg-type]
        return RowStep("fused", c=c, key=key, adam_rows=adam_rows, sgd_rows=sgd_rows)

    def extra_repr(self) -> str:
        value = float(self.c.detach()) if self.learnable else self._fixed_c
        return f"c={value:.4g}, learnable={self.learnable}"


class HyperbolicManifold(CurvedManifold):
    """A model of hyperbolic space of curvature ``-c`` (see :class:`CurvedManifold`)."""
