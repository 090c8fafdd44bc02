"""``hypergeo.poincare``: one class per op, each with smoke, exception, oracle and gradcheck.

The oracle is :mod:`mp_oracle` (textbook formulas at 50 digits) on float64 inputs that reach
``1 - 1e-5`` of the radius; gradcheck runs in float64 on interior points and includes the
gradient with respect to a tensor curvature ``c``.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import mp_oracle as O
import pytest
import torch
from strategies import FRACTIONS, INTERIOR, random_points, random_tangents
from torch import Tensor

from hypergeo import poincare as P

D = 4
CURVATURES = (1e-4, 1.0, 30.0)
#: float64 vs the 50-digit oracle, norm-wise relative (inputs up to 1 - 1e-5 of the radius).
ORACLE_RTOL = 1e-10
BAD_CURVATURES = [0.0, -1.0, float("nan"), float("inf"), torch.tensor([1.0, -2.0])]


def _gen(seed: int = 0) -> torch.Generator:
    return torch.Generator().manual_seed(seed)


def _assert_rel(actual: Tensor, expected: Tensor, rtol: float, floor: float) -> None:
    """Row-wise ``|a - e| <= rtol * max(|e|, floor)`` (norm over the last axis for vectors)."""
    if actual.dim() == expected.dim() and actual.dim() >= 2:
        err = torch.linalg.vector_norm(actual - expected, dim=-1)
        ref = torch.linalg.vector_norm(expected, dim=-1)
    else:
        err, ref = (actual - expected).abs(), expected.abs()
    bound = rtol * ref.clamp_min(floor)
    worst = int(torch.argmax(err / bound))
    assert bool((err <= bound).all()), (
        f"row {worst}: error {float(err[worst]):.3e} > {float(bound[worst]):.3e} "
        f"(actual {actual[worst].tolist()}, expected {expected[worst].tolist()})"
    )


class _OpTest:
    """Common parts; subclasses set ``name``, ``kinds`` and ``oracle``.

    ``kinds`` gives one letter per positional argument: ``p`` a point, ``t`` a tangent vector,
    ``M`` a matrix ``(D + 1, D)``, ``r`` a scalar per row ``(..., 1)``.
    """

    name: str
    kinds: tuple[str, ...]
    vector_out: bool = True
    oracle_fractions: tuple[float, ...] = FRACTIONS
    tangent_scale: float = 1.0

    def fn(self, *args: Tensor, c: float | Tensor) -> Tensor:
        return getattr(P, self.name)(*args, c=c)

    def make(
        self,
        gen: torch.Generator,
        lead: tuple[int, ...],
        c: float,
        dtype: torch.dtype = torch.float64,
        fractions: tuple[float, ...] = FRACTIONS,
    ) -> list[Tensor]:
        args = []
        for kind in self.kinds:
            if kind == "p":
                args.append(random_points(gen, (*lead, D), c, dtype, fractions))
            elif kind == "t":
                args.append(random_tangents(gen, (*lead, D), c, dtype, self.tangent_scale))
            elif kind == "M":
                args.append(torch.randn(D + 1, D, generator=gen, dtype=torch.float64).to(dtype))
            elif kind == "r":
                r = 3.0 * torch.rand((*lead, 1), generator=gen, dtype=torch.float64) - 1.5
                args.append(r.to(dtype))
        return args

    def oracle(self, *args: Tensor, c: float) -> Tensor:
        raise NotImplementedError

    def out_dim(self) -> int:
        return D + 1 if "M" in self.kinds else D

    # -- smoke ------------------------------------------------------------------------------

    @pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
    def test_smoke(self, dtype: torch.dtype) -> None:
        args = self.make(_gen(1), (2, 3), 1.0, dtype)
        out = self.fn(*args, c=1.0)
        expected = (2, 3, self.out_dim()) if self.vector_out else (2, 3)
        assert out.shape == expected
        assert out.dtype == dtype
        assert bool(torch.isfinite(out).all())

    def test_tensor_curvature_per_row(self) -> None:
        """A ``(n, 1)`` curvature tensor acts row by row like the scalar calls."""
        cs = torch.tensor([[0.5], [1.0], [4.0]], dtype=torch.float64)
        args = self.make(_gen(3), (3,), 4.0, fractions=INTERIOR)
        out = self.fn(*args, c=cs)
        for i in range(3):
            row = [a if k == "M" else a[i : i + 1] for a, k in zip(args, self.kinds, strict=True)]
            torch.testing.assert_close(out[i : i + 1], self.fn(*row, c=float(cs[i])))

    # -- exceptions -------------------------------------------------------------------------

    @pytest.mark.parametrize("bad", BAD_CURVATURES, ids=["zero", "neg", "nan", "inf", "tensor"])
    def test_bad_curvature(self, bad: float | Tensor) -> None:
        args = self.make(_gen(4), (2,), 1.0)
        with pytest.raises(ValueError, match=r"c must be .*> 0.*got"):
            self.fn(*args, c=bad)

    def test_not_a_point(self) -> None:
        args = self.make(_gen(5), (2,), 1.0)
        first = self.kinds.index("p") if "p" in self.kinds else self.kinds.index("t")
        bad = list(args)
        bad[first] = torch.tensor(0.5, dtype=torch.float64)
        with pytest.raises(ValueError, match=r"must have shape \(\.\.\., D\).*0-d"):
            self.fn(*bad, c=1.0)
        bad[first] = torch.ones(2, D, dtype=torch.int64)
        with pytest.raises(ValueError, match=r"floating-point tensor, got dtype torch.int64"):
            self.fn(*bad, c=1.0)

    # -- oracle -----------------------------------------------------------------------------

    @pytest.mark.parametrize("c", CURVATURES)
    def test_oracle(self, c: float) -> None:
        args = self.make(_gen(7), (24,), c, fractions=self.oracle_fractions)
        out = self.fn(*args, c=c)
        _assert_rel(out, self.oracle(*args, c=c), ORACLE_RTOL, floor=1e-6 / math.sqrt(c))

    # -- gradcheck --------------------------------------------------------------------------

    @pytest.mark.parametrize("c", [0.3, 2.0])
    def test_gradcheck(self, c: float) -> None:
        args = [a.requires_grad_() for a in self.make(_gen(8), (3,), c, fractions=INTERIOR)]
        ct = torch.tensor(c, dtype=torch.float64, requires_grad=True)

        def f(*inputs: Tensor) -> Tensor:
            return self.fn(*inputs[:-1], c=inputs[-1])

        assert torch.autograd.gradcheck(f, (*args, ct))


class _PairOpTest(_OpTest):
    """Ops with two or more point / tangent arguments: their shapes must agree."""

    def test_broadcast(self) -> None:
        """Leading axes broadcast: ``(2, 3, D)`` against ``(3, D)`` equals the expanded call."""
        args = self.make(_gen(2), (2, 3), 0.5)
        rows = [i for i, k in enumerate(self.kinds) if k in "ptr"]
        short = [a[0] if i in rows[1:] else a for i, a in enumerate(args)]
        full = [a.expand(2, *a.shape) if i in rows[1:] else a for i, a in enumerate(short)]
        torch.testing.assert_close(self.fn(*short, c=0.5), self.fn(*full, c=0.5))

    def test_mismatched_shapes(self) -> None:
        rows = [i for i, k in enumerate(self.kinds) if k in "pt"]
        args = self.make(_gen(6), (3,), 1.0)
        bad = list(args)
        bad[rows[1]] = torch.zeros(3, D + 1, dtype=torch.float64)
        with pytest.raises(
            ValueError, match=rf"last \(manifold\) dimension.*\(3, {D}\).*\(3, {D + 1}\)"
        ):
            self.fn(*bad, c=1.0)
        bad[rows[1]] = torch.zeros(4, D, dtype=torch.float64)
        with pytest.raises(ValueError, match=rf"broadcast.*\(3, {D}\).*\(4, {D}\)"):
            self.fn(*bad, c=1.0)


def _rows(fn: Callable, c: float, *args: Tensor) -> Tensor:
    return O.evaluate(fn, *args, c=c)


class TestMobiusAdd(_PairOpTest):
    name, kinds = "mobius_add", ("p", "p")

    def oracle(self, x: Tensor, y: Tensor, *, c: float) -> Tensor:
        return _rows(O.mobius_add, c, x, y)

    def test_identity_and_inverse(self) -> None:
        x = random_points(_gen(9), (16, D), 2.0)
        zero = torch.zeros_like(x)
        torch.testing.assert_close(P.mobius_add(zero, x, c=2.0), x)
        torch.testing.assert_close(P.mobius_add(x, zero, c=2.0), x)
        torch.testing.assert_close(P.mobius_add(-x, x, c=2.0), zero, atol=1e-12, rtol=0)


class TestMobiusScalarMul(_OpTest):
    name, kinds = "mobius_scalar_mul", ("r", "p")

    def fn(self, r: Tensor, x: Tensor, *, c: float | Tensor) -> Tensor:
        return P.mobius_scalar_mul(r, x, c=c)

    def oracle(self, r: Tensor, x: Tensor, *, c: float) -> Tensor:
        return _rows(lambda rr, xx, cc: O.mobius_scalar_mul(rr[0], xx, cc), c, r, x)

    def test_broadcast(self) -> None:
        """``r: (3, 1)`` against ``x: (2, 3, D)`` equals the expanded call."""
        r, x = self.make(_gen(2), (2, 3), 1.0)
        torch.testing.assert_close(
            P.mobius_scalar_mul(r[0], x, c=1.0), P.mobius_scalar_mul(r[0].expand(2, 3, 1), x, c=1.0)
        )

    def test_float_scalar(self) -> None:
        x = random_points(_gen(10), (8, D), 1.0, fractions=INTERIOR)
        torch.testing.assert_close(P.mobius_scalar_mul(1.0, x, c=1.0), x)
        torch.testing.assert_close(P.mobius_scalar_mul(2.0, x, c=1.0), P.mobius_add(x, x, c=1.0))


class TestMobiusMatvec(_OpTest):
    name, kinds = "mobius_matvec", ("M", "p")

    def oracle(self, M: Tensor, x: Tensor, *, c: float) -> Tensor:
        rows = [O.vec(m) for m in M]
        return _rows(lambda xx, cc: O.mobius_matvec(rows, xx, cc), c, x)

    def test_bad_matrix(self) -> None:
        x = torch.zeros(3, D, dtype=torch.float64)
        with pytest.raises(
            ValueError, match=rf"M must have shape \(out, {D}\).*got \(5, {D + 1}\)"
        ):
            P.mobius_matvec(torch.zeros(5, D + 1, dtype=torch.float64), x, c=1.0)
        with pytest.raises(ValueError, match=r"M must have shape.*got \(4,\)"):
            P.mobius_matvec(torch.zeros(4, dtype=torch.float64), x, c=1.0)

    def test_batched_matrix(self) -> None:
        """``M: (..., out, in)`` acts per leading index."""
        gen = _gen(11)
        M = torch.randn(3, D + 1, D, generator=gen, dtype=torch.float64)
        x = random_points(gen, (3, D), 1.0, fractions=INTERIOR)
        out = P.mobius_matvec(M, x, c=1.0)
        for i in range(3):
            torch.testing.assert_close(out[i], P.mobius_matvec(M[i], x[i], c=1.0))

    def test_zero_image(self) -> None:
        """``Mx = 0`` maps to the origin, with finite gradients."""
        x = random_points(_gen(12), (4, D), 1.0, fractions=INTERIOR).requires_grad_()
        M = torch.zeros(2, D, dtype=torch.float64, requires_grad=True)
        out = P.mobius_matvec(M, x, c=1.0)
        assert bool((out == 0).all())
        out.sum().backward()
        assert bool(torch.isfinite(x.grad).all() and torch.isfinite(M.grad).all())


class TestExpmap(_PairOpTest):
    name, kinds = "expmap", ("p", "t")
    tangent_scale = 0.5

    def oracle(self, x: Tensor, u: Tensor, *, c: float) -> Tensor:
        return _rows(O.expmap, c, x, u)


class TestLogmap(_PairOpTest):
    name, kinds = "logmap", ("p", "p")

    def oracle(self, x: Tensor, y: Tensor, *, c: float) -> Tensor:
        return _rows(O.logmap, c, x, y)

    def test_close_points(self) -> None:
        """Pairs ``1e-9 R`` apart stay accurate near the boundary (no cancellation)."""
        gen = _gen(13)
        x = random_points(gen, (12, D), 1.0, fractions=(0.3, 0.9, 0.999))
        y = x + 1e-9 * random_tangents(gen, (12, D), 1.0)
        _assert_rel(P.logmap(x, y, c=1.0), _rows(O.logmap, 1.0, x, y), 1e-6, floor=0.0)


class TestExpmap0(_OpTest):
    name, kinds = "expmap0", ("t",)

    def oracle(self, u: Tensor, *, c: float) -> Tensor:
        return _rows(O.expmap0, c, u)


class TestLogmap0(_OpTest):
    name, kinds = "logmap0", ("p",)

    def oracle(self, y: Tensor, *, c: float) -> Tensor:
        return _rows(O.logmap0, c, y)


class TestDist(_PairOpTest):
    name, kinds, vector_out = "dist", ("p", "p"), False

    def oracle(self, x: Tensor, y: Tensor, *, c: float) -> Tensor:
        return _rows(O.dist, c, x, y)

    def test_keepdim(self) -> None:
        x, y = self.make(_gen(14), (5,), 1.0)
        torch.testing.assert_close(P.dist(x, y, c=1.0, keepdim=True), P.dist(x, y, c=1.0)[:, None])

    def test_close_pairs_near_boundary(self) -> None:
        """Separations of ``1e-3`` of the remaining distance to the boundary, up to 1 - 1e-9.

        Rounding ``|x|`` alone moves ``1 - |x|`` by ``eps / gap`` relative, so that is the
        floor any float64 method can reach on these (exact) inputs: assert twice that.
        """
        gen = _gen(15)
        x = random_points(gen, (32, D), 1.0, fractions=(0.9, 0.999, 1 - 1e-6, 1 - 1e-9))
        gap = 1.0 - torch.linalg.vector_norm(x, dim=-1, keepdim=True)
        y = x - 1e-3 * gap * x / torch.linalg.vector_norm(x, dim=-1, keepdim=True)
        y = y + 1e-4 * gap * random_tangents(gen, (32, D), 1.0)
        d, ref = P.dist(x, y, c=1.0), _rows(O.dist, 1.0, x, y)
        floor = torch.finfo(torch.float64).eps / gap.squeeze(-1)
        rel = (d - ref).abs() / ref
        assert bool((rel <= 2 * floor + 1e-13).all()), (rel / floor).max()


class TestProject(_OpTest):
    name, kinds = "project", ("p",)

    def oracle(self, x: Tensor, *, c: float) -> Tensor:
        return x  # the sample points lie inside the ball: projection is the identity

    @pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
    def test_outside_points(self, dtype: torch.dtype) -> None:
        """Points on or outside the boundary come back to its inner edge, along their ray."""
        c = 2.0
        x = random_points(_gen(16), (9, D), c, dtype, fractions=(1.0, 1.5, 10.0))
        out = P.project(x, c=c)
        # The scale puts s|x| at 1 - eps; re-measuring the rounded output may land within one
        # rounding step of the boundary, where every kernel's floor keeps results finite.
        eps = torch.finfo(dtype).eps
        r = math.sqrt(c) * torch.linalg.vector_norm(out, dim=-1)
        assert bool((r <= 1 + eps).all() and (r >= 1 - 4 * eps).all()), r - 1
        assert bool(torch.isfinite(P.lambda_x(out, c=c)).all())
        assert bool(torch.isfinite(P.logmap0(out, c=c)).all())
        cos = torch.nn.functional.cosine_similarity(out, x, dim=-1)
        torch.testing.assert_close(cos, torch.ones_like(cos))


class TestLambdaX(_OpTest):
    name, kinds, vector_out = "lambda_x", ("p",), False

    def oracle(self, x: Tensor, *, c: float) -> Tensor:
        return _rows(O.lambda_x, c, x)


class TestInner(_PairOpTest):
    name, kinds, vector_out = "inner", ("p", "t", "t"), False

    def oracle(self, x: Tensor, u: Tensor, v: Tensor, *, c: float) -> Tensor:
        return _rows(O.inner, c, x, u, v)


class TestNorm(_PairOpTest):
    name, kinds, vector_out = "norm", ("p", "t"), False

    def oracle(self, x: Tensor, u: Tensor, *, c: float) -> Tensor:
        return _rows(lambda xx, uu, cc: O.mpmath.sqrt(O.inner(xx, uu, uu, cc)), c, x, u)


class TestGyration(_PairOpTest):
    name, kinds = "gyration", ("p", "p", "t")

    def oracle(self, u: Tensor, v: Tensor, w: Tensor, *, c: float) -> Tensor:
        return _rows(O.gyration, c, u, v, w)

    def test_isometry_fixing_origin(self) -> None:
        """``|gyr[u, v] w| = |w|`` and ``gyr[u, v] 0 = 0``."""
        u, v, w = self.make(_gen(17), (16,), 1.0)
        g = P.gyration(u, v, w, c=1.0)
        torch.testing.assert_close(
            torch.linalg.vector_norm(g, dim=-1), torch.linalg.vector_norm(w, dim=-1)
        )
        zero = P.gyration(u, v, torch.zeros_like(w), c=1.0)
        assert bool((zero == 0).all())


class TestTransp(_PairOpTest):
    name, kinds = "transp", ("p", "p", "t")

    def oracle(self, x: Tensor, y: Tensor, v: Tensor, *, c: float) -> Tensor:
        return _rows(O.transp, c, x, y, v)


class TestTransp0(_PairOpTest):
    name, kinds = "transp0", ("p", "t")

    def oracle(self, y: Tensor, u: Tensor, *, c: float) -> Tensor:
        return _rows(lambda yy, uu, cc: O.transp([O.mpf(0)] * D, yy, uu, cc), c, y, u)


class TestEgrad2rgrad(_PairOpTest):
    name, kinds = "egrad2rgrad", ("p", "t")

    def oracle(self, x: Tensor, g: Tensor, *, c: float) -> Tensor:
        return _rows(O.egrad2rgrad, c, x, g)


class TestPoincareToKlein(_OpTest):
    name, kinds = "poincare_to_klein", ("p",)

    def oracle(self, x: Tensor, *, c: float) -> Tensor:
        return _rows(O.poincare_to_klein, c, x)


class TestKleinToPoincare(_OpTest):
    name, kinds = "klein_to_poincare", ("p",)
    # Klein points near the boundary square the distance to it: 1 - 1e-10 is as deep as the
    # oracle comparison stays meaningful for inputs given to 16 digits.
    oracle_fractions = (0.0, 1e-6, 0.3, 0.7, 0.9, 0.99, 0.999)

    def oracle(self, k: Tensor, *, c: float) -> Tensor:
        return _rows(O.klein_to_poincare, c, k)


class TestEinsteinMidpoint:
    """``einstein_midpoint(x (..., N, D), weights (..., N), dim=-2)``."""

    @staticmethod
    def _oracle(x: Tensor, w: Tensor, c: float) -> Tensor:
        out = []
        for xs, ws in zip(x, w, strict=True):
            m = O.einstein_midpoint([O.vec(p) for p in xs], [O.mpf(float(t)) for t in ws], O.mpf(c))
            out.append([float(t) for t in m])
        return torch.tensor(out, dtype=torch.float64)

    @pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
    def test_smoke(self, dtype: torch.dtype) -> None:
        x = random_points(_gen(20), (2, 3, 5, D), 1.0, dtype)
        assert P.einstein_midpoint(x, c=1.0).shape == (2, 3, D)
        assert P.einstein_midpoint(x, c=1.0, keepdim=True).shape == (2, 3, 1, D)
        assert P.einstein_midpoint(x, c=1.0, dim=1).shape == (2, 5, D)
        assert P.einstein_midpoint(x, c=1.0, dim=0).dtype == dtype

    @pytest.mark.parametrize("c", CURVATURES)
    def test_oracle(self, c: float) -> None:
        gen = _gen(21)
        x = random_points(gen, (10, 6, D), c)
        w = torch.rand(10, 6, generator=gen, dtype=torch.float64)
        _assert_rel(
            P.einstein_midpoint(x, w, c=c), self._oracle(x, w, c), ORACLE_RTOL, 1e-6 / math.sqrt(c)
        )
        ones = torch.ones(10, 6, dtype=torch.float64)
        _assert_rel(
            P.einstein_midpoint(x, c=c), self._oracle(x, ones, c), ORACLE_RTOL, 1e-6 / math.sqrt(c)
        )

    def test_dim_and_broadcast_weights(self) -> None:
        gen = _gen(22)
        x = random_points(gen, (5, 3, D), 1.0)
        w = torch.rand(5, 1, generator=gen, dtype=torch.float64)
        torch.testing.assert_close(
            P.einstein_midpoint(x, w, c=1.0, dim=0),
            P.einstein_midpoint(x.transpose(0, 1), w.T.expand(3, 5), c=1.0),
        )

    def test_masking_and_zero_weights(self) -> None:
        gen = _gen(23)
        x = random_points(gen, (4, 5, D), 1.0, fractions=INTERIOR)
        w = torch.tensor([1.0, 2.0, 0.0, 0.0, 0.5], dtype=torch.float64).expand(4, 5)
        torch.testing.assert_close(
            P.einstein_midpoint(x, w, c=1.0),
            P.einstein_midpoint(x[:, [0, 1, 4]], w[:, [0, 1, 4]], c=1.0),
        )
        zero = P.einstein_midpoint(x, torch.zeros(4, 5, dtype=torch.float64), c=1.0)
        assert bool((zero == 0).all())

    def test_exceptions(self) -> None:
        x = torch.zeros(2, 3, D, dtype=torch.float64)
        with pytest.raises(ValueError, match=r"x must have shape \(\.\.\., N, D\).*\(4,\)"):
            P.einstein_midpoint(torch.zeros(D, dtype=torch.float64), c=1.0)
        with pytest.raises(ValueError, match=r"dim must not be the last \(manifold\) axis.*got -1"):
            P.einstein_midpoint(x, c=1.0, dim=-1)
        with pytest.raises(ValueError, match=r"dim must index a points axis.*got 5"):
            P.einstein_midpoint(x, c=1.0, dim=5)
        with pytest.raises(
            ValueError,
            match=r"weights must broadcast to x.shape\[:-1\] = \(2, 3\), got shape \(4,\)",
        ):
            P.einstein_midpoint(x, torch.ones(4, dtype=torch.float64), c=1.0)
        for bad in BAD_CURVATURES:
            with pytest.raises(ValueError, match=r"c must be"):
                P.einstein_midpoint(x, c=bad)

    @pytest.mark.parametrize("c", [0.3, 2.0])
    def test_gradcheck(self, c: float) -> None:
        gen = _gen(24)
        x = random_points(gen, (2, 4, D), c, fractions=INTERIOR).requires_grad_()
        w = (0.1 + torch.rand(2, 4, generator=gen, dtype=torch.float64)).requires_grad_()
        ct = torch.tensor(c, dtype=torch.float64, requires_grad=True)
        assert torch.autograd.gradcheck(lambda a, b, k: P.einstein_midpoint(a, b, c=k), (x, w, ct))
