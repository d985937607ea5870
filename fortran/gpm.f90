!> Gradient Particle MHD (Maron & Howes 2003): weighted least-squares polynomial fits around
!> each particle and the hydrodynamic right-hand sides built on them.
!>
!> Fit (sec. 2.2, eqs. 2-5): around particle i, with u = (x_j - x_i)/h_i and weights
!> w_j = m_j W(r_ij, h_i) (eq. 11, the Gaussian truncated at h_i; its normalisation cancels),
!> W = exp(-4 r^2/h^2) - wcut for r < h: wcut = 0 is the paper's weight, which jumps from e^-4 to
!> 0 at r = h, so a neighbour crossing h (or a lattice shell sitting on it) changes the fit by a
!> finite step; wcut = e^-4 makes W continuous there (scene key scheme.weight, gpmtree.kernels),
!> minimise sum_j w_j (f_j - f_i - sum_a c_a phi_a(u_j))^2 over the hierarchical monomial basis
!> phi = (1, u_x, u_y, u_z, [u_x^2, u_y^2, u_z^2, u_x u_y, u_x u_z, u_y u_z, [cubics]]).
!> Fitting f_j - f_i instead of f_j only shifts the constant coefficient (eq. 2's A_0) and keeps
!> the sums free of cancellation.  The normal matrix M_ab = sum w phi_a phi_b is the paper's
!> 4x4 / 10x10 / 20x20 (3-D) or 3x3 / 6x6 / 10x10 (2-D); it is factored once per particle
!> (Cholesky, gpm_linalg) and back-substituted for every field.  Then
!>   value_i = f_i + c_1,  grad_d f = c_{1+d}/h_i,  lap f = 2 sum_d c_{dd}/h_i^2 (order >= 2).
!> Fallback, counted: if the scaled matrix is not positive definite or its condition estimate
!> is below rcond_min, the particle drops to first order (the leading (ndim+1) block of the same
!> matrix); if that fails too its gradients are zero and it is counted as failed.
!>
!> Hydrodynamics (sec. 3.1-3.2): eqs. (6), (8), (9), (17) with artificial viscosity (14)-(16):
!>   dv_i/dt = -grad(P + q)/rho_i,  drho_i/dt = -rho_i div v,
!>   de_i/dt = -(P_i + qbar_i)/rho_i div v.
!> The viscous pressure q_ij of each approaching neighbour j is eq. (14) with the pairwise
!> divergence D_ij = (v_i - v_j).(x_i - x_j)/(r_ij^2 + (eps h_i)^2/4) of eq. (16):
!>   q_ij = rho_ij (-alpha h_i c_ij D_ij + beta h_i^2 D_ij^2) if D_ij < 0, else 0,
!> with rho_ij = (rho_i + rho_j)/2 and c_ij = (c_i + c_j)/2 (q_ii = 0).  grad q is fitted with
!> the same factorisation.  The matching heating uses qbar_i, the kernel-weighted mean of the
!> q_ij, so that the work of the viscous force, int v.grad q dV = -int q div v dV, returns to the
!> internal energy (total energy is then conserved to the accuracy of the fits).
module gpm_gpm
  use gpm_kinds, only: dp, i4, i8
  use gpm_linalg, only: spd_factor, spd_solve
  implicit none
  private
  !> Largest basis (3-D order 3): leading dimension of the per-particle moment and fit arrays.
  integer, parameter :: nbx = 20
  real(dp), parameter :: pi = 3.14159265358979323846_dp
  public :: nbasis, gpm_fit_fields, gpm_hydro, gpm_operators, gpm_hydro_conservative, max_row, &
            gpm_balance_residual, gpm_balance_weights, gpm_balance_apply, gpm_pair_vectors, &
            gpm_pair_divergence, gpm_pair_adjoint

contains

  !> Number of monomials of total degree <= order in ndim variables: C(ndim+order, order).
  pure integer function nbasis(ndim, order) result(nb)
    integer, intent(in) :: ndim, order
    select case (ndim)
    case (1)
      nb = order + 1
    case (2)
      nb = (order + 1)*(order + 2)/2
    case default
      nb = (order + 1)*(order + 2)*(order + 3)/6
    end select
  end function nbasis

  !> x if keep, else +0: merge(x, 0.0_dp, keep) with the selection done on the bits, so that gcc
  !> cannot sink the computation of x into a branch on keep (it does so for merge, and a branch
  !> on the sign of a pair's velocity divergence is unpredictable).  Same value as the merge.
  pure elemental real(dp) function select_or_zero(x, keep) result(y)
    real(dp), intent(in) :: x
    logical, intent(in) :: keep
    y = transfer(iand(transfer(x, 0_i8), merge(-1_i8, 0_i8, keep)), 0.0_dp)
  end function select_or_zero

  !> Longest CSR row (sizes the per-call work arrays).
  pure integer function max_row(nq, offsets) result(m)
    integer, intent(in) :: nq
    integer(i8), intent(in) :: offsets(nq + 1)
    integer :: i
    m = 1
    do i = 1, nq
      m = max(m, int(offsets(i + 1) - offsets(i)))
    end do
  end function max_row

  !> The basis phi(1:nb) at one scaled offset u(1:ndim).  Order of the terms: 1; linear
  !> x, y, z; squares x^2, y^2, z^2; cross terms xy, xz, yz; cubes x^3, y^3, z^3; then
  !> x^2 y, x^2 z, y^2 x, y^2 z, z^2 x, z^2 y, xyz (fewer in lower dimension).
  pure subroutine basis_point(ndim, order, u, phi)
    integer, intent(in) :: ndim, order
    real(dp), intent(in) :: u(ndim)
    real(dp), intent(out) :: phi(*)
    integer :: a, d, e

    phi(1) = 1.0_dp
    ! fixed-length copies: a copy of run-time length ndim becomes a memcpy call per point
    select case (ndim)
    case (3)
      phi(2:4) = u(1:3)
    case (2)
      phi(2:3) = u(1:2)
    case default
      phi(2) = u(1)
    end select
    if (order < 2) return
    a = ndim + 1
    do d = 1, ndim
      a = a + 1
      phi(a) = u(d)*u(d)
    end do
    do d = 1, ndim
      do e = d + 1, ndim
        a = a + 1
        phi(a) = u(d)*u(e)
      end do
    end do
    if (order < 3) return
    do d = 1, ndim
      a = a + 1
      phi(a) = u(d)**3
    end do
    do d = 1, ndim
      do e = 1, ndim
        if (e == d) cycle
        a = a + 1
        phi(a) = u(d)*u(d)*u(e)
      end do
    end do
    if (ndim == 3) then
      a = a + 1
      phi(a) = u(1)*u(2)*u(3)
    end if
  end subroutine basis_point

  !> Gather the neighbours j of particle i inside its own sphere r_ij < h_i into packed,
  !> neighbour-contiguous rows, in CSR row order: jl(k) = j, r2l(k) = r_ij^2, the weight
  !> w(k) = m_j (exp(-4 r_ij^2/h_i^2) - wcut) (see the module header) and the basis
  !> p(1:nb, k) = phi(u_ij) of order `order`, u_ij = (x_j - x_i)/h_i (so p(1+d, k) = u_d), and the
  !> weighted basis wp(1:nb, k) = w(k) p(1:nb, k).
  pure subroutine gather(ndim, ntot, order, i, pos, mass, hi, wcut, k0, k1, indices, ld, nn, jl, r2l, w, p, wp)
    integer, intent(in) :: ndim, ntot, order, i, ld
    real(dp), intent(in) :: pos(ndim, ntot), mass(ntot), hi, wcut
    integer(i8), intent(in) :: k0, k1
    integer(i4), intent(in) :: indices(*)
    integer, intent(out) :: nn
    integer, intent(out) :: jl(ld)
    real(dp), intent(out) :: r2l(ld), w(ld), p(nbx, ld), wp(nbx, ld)
    integer(i8) :: k
    integer :: j, d, l, nb
    real(dp) :: dx(3), u(3), r2, h2, invh, xi, yi, zi, dx1, dx2, dx3

    nb = nbasis(ndim, order)
    h2 = hi*hi
    invh = 1.0_dp/hi
    ! pass 1, branch-free compaction: every candidate is written to slot nn + 1, which is kept
    ! (nn advanced) only when r_ij < h_i; the offsets are kept in p(2:1+ndim, :) meanwhile
    nn = 0
    if (ndim == 3) then                  ! scalars: no round trip of dx through the stack
      xi = pos(1, i)
      yi = pos(2, i)
      zi = pos(3, i)
      do k = k0 + 1, k1
        j = indices(k) + 1
        dx1 = pos(1, j) - xi
        dx2 = pos(2, j) - yi
        dx3 = pos(3, j) - zi
        r2 = 0.0_dp + dx1*dx1 + dx2*dx2 + dx3*dx3
        jl(nn + 1) = j
        r2l(nn + 1) = r2
        p(2, nn + 1) = dx1
        p(3, nn + 1) = dx2
        p(4, nn + 1) = dx3
        nn = nn + merge(1, 0, r2 < h2)
      end do
    else
      do k = k0 + 1, k1
        j = indices(k) + 1
        r2 = 0.0_dp
        do d = 1, ndim
          dx(d) = pos(d, j) - pos(d, i)
          r2 = r2 + dx(d)*dx(d)
        end do
        jl(nn + 1) = j
        r2l(nn + 1) = r2
        select case (ndim)               ! fixed lengths (see basis_point)
        case (2)
          p(2:3, nn + 1) = dx(1:2)
        case default
          p(2, nn + 1) = dx(1)
        end select
        nn = nn + merge(1, 0, r2 < h2)
      end do
    end if
    ! pass 2 over the kept rows: weights (scalar exp: gfortran would otherwise call glibc's
    ! 2-wide exp, whose last bits differ from the scalar one's, on lanes that depend on nn)
    !GCC$ novector
    do l = 1, nn
      w(l) = mass(jl(l))*(exp(-4.0_dp*r2l(l)/h2) - wcut)
    end do
    ! pass 3: basis and weighted basis, written from registers (3-D orders 1 and 2 inline: the
    ! general path's 16-byte reload of basis_point's 8-byte stores stalls store forwarding)
    if (ndim == 3 .and. order == 1) then
      do l = 1, nn
        call basis_3d(1, p(2, l)*invh, p(3, l)*invh, p(4, l)*invh, w(l), p(:, l), wp(:, l))
      end do
    else if (ndim == 3 .and. order == 2) then
      do l = 1, nn
        call basis_3d(2, p(2, l)*invh, p(3, l)*invh, p(4, l)*invh, w(l), p(:, l), wp(:, l))
      end do
    else
      do l = 1, nn
        do d = 1, ndim
          u(d) = p(1 + d, l)*invh
        end do
        call basis_point(ndim, order, u, p(:, l))
        !GCC$ novector
        do d = 1, nb
          wp(d, l) = w(l)*p(d, l)
        end do
      end do
    end if
  end subroutine gather

  !> The 3-D basis of order 1 or 2 at u = (u1, u2, u3) (the terms and their order as in
  !> basis_point, the same products) and the weighted basis wp = w phi, from registers.
  pure subroutine basis_3d(order, u1, u2, u3, w, p, wp)
    integer, intent(in) :: order
    real(dp), intent(in) :: u1, u2, u3, w
    real(dp), intent(out) :: p(nbx), wp(nbx)
    real(dp) :: q

    p(1) = 1.0_dp
    p(2) = u1
    p(3) = u2
    p(4) = u3
    wp(1) = w*1.0_dp
    wp(2) = w*u1
    wp(3) = w*u2
    wp(4) = w*u3
    if (order < 2) return
    q = u1*u1
    p(5) = q
    wp(5) = w*q
    q = u2*u2
    p(6) = q
    wp(6) = w*q
    q = u3*u3
    p(7) = q
    wp(7) = w*q
    q = u1*u2
    p(8) = q
    wp(8) = w*q
    q = u1*u3
    p(9) = q
    wp(9) = w*q
    q = u2*u3
    p(10) = q
    wp(10) = w*q
  end subroutine basis_3d

  !> Moments and right-hand sides of one particle's fit as rank-1 updates over its packed
  !> neighbour rows, in row order:
  !>   m(a, b) = sum_k (w_k p_ak) p_bk  (a >= b, the lower triangle spd_factor reads),
  !>   r(a, f) = sum_k (w_k p_ak) df_fk.
  !> Each entry is the same sequence of operations as the dot product over k (products first,
  !> then the running sum from k = 1), so the result does not depend on nb or on the other
  !> entries; the loops over a (the basis index) are what the compiler vectorises.  Called with
  !> literal nb (see moments) so that -O3 clones it with compile-time sizes.
  pure subroutine moments_nb(nb, nf, nn, ld, p, wp, ldf, df, m, r)
    integer, intent(in) :: nb, nf, nn, ld, ldf
    real(dp), intent(in) :: p(nbx, ld), wp(nbx, ld), df(ldf, *)
    real(dp), intent(out) :: m(nbx, nbx), r(nbx, *)
    integer :: k, b, f

    m(1:nb, 1:nb) = 0.0_dp
    r(1:nb, 1:nf) = 0.0_dp
    do k = 1, nn
      do b = 1, nb
        m(b:nb, b) = m(b:nb, b) + wp(b:nb, k)*p(b, k)
      end do
      do f = 1, nf
        r(1:nb, f) = r(1:nb, f) + wp(1:nb, k)*df(f, k)
      end do
    end do
  end subroutine moments_nb

  !> moments_nb dispatched to fixed sizes for the common bases (3-D order 1 and 2, 2-D order 2).
  pure subroutine moments(nb, nf, nn, ld, p, wp, ldf, df, m, r)
    integer, intent(in) :: nb, nf, nn, ld, ldf
    real(dp), intent(in) :: p(nbx, ld), wp(nbx, ld), df(ldf, *)
    real(dp), intent(out) :: m(nbx, nbx), r(nbx, *)

    select case (nb)
    case (4)
      if (nf == 0 .or. nf == 5) then
        call moments_4_fused(nf, nn, ld, p, wp, ldf, df, m, r)
      else
        call moments_4(nf, nn, ld, p, wp, ldf, df, m, r)
      end if
    case (6)
      call moments_6(nf, nn, ld, p, wp, ldf, df, m, r)
    case (10)
      call moments_10(nf, nn, ld, p, wp, ldf, df, m, r)
    case default
      call moments_nb(nb, nf, nn, ld, p, wp, ldf, df, m, r)
    end select
  end subroutine moments

  !> moments_4 for nf = 0 (the operators) or 5 (the 3-D hydro fields P, q, v): every column of m
  !> and r in one pass over the rows, each entry in its own accumulator (the same sum of the same
  !> products in the same order as moments_4, so the same bits), so that one load of wp(:, k)
  !> serves all columns and the 16 independent sums overlap instead of waiting on each other.
  pure subroutine moments_4_fused(nf, nn, ld, p, wp, ldf, df, m, r)
    integer, intent(in) :: nf, nn, ld, ldf
    real(dp), intent(in) :: p(nbx, ld), wp(nbx, ld), df(ldf, *)
    real(dp), intent(out) :: m(nbx, nbx), r(nbx, *)
    integer :: k
    real(dp) :: m1(4), m2(4), m3(2), m4(2), r1(4), r2(4), r3(4), r4(4), r5(4)

    m1 = 0.0_dp
    m2 = 0.0_dp
    m3 = 0.0_dp
    m4 = 0.0_dp
    if (nf == 0) then
      do k = 1, nn
        m1 = m1 + wp(1:4, k)*p(1, k)
        m2 = m2 + wp(1:4, k)*p(2, k)
        m3 = m3 + wp(3:4, k)*p(3, k)
        m4 = m4 + wp(3:4, k)*p(4, k)
      end do
    else
      r1 = 0.0_dp
      r2 = 0.0_dp
      r3 = 0.0_dp
      r4 = 0.0_dp
      r5 = 0.0_dp
      do k = 1, nn
        m1 = m1 + wp(1:4, k)*p(1, k)
        m2 = m2 + wp(1:4, k)*p(2, k)
        m3 = m3 + wp(3:4, k)*p(3, k)
        m4 = m4 + wp(3:4, k)*p(4, k)
        r1 = r1 + wp(1:4, k)*df(1, k)
        r2 = r2 + wp(1:4, k)*df(2, k)
        r3 = r3 + wp(1:4, k)*df(3, k)
        r4 = r4 + wp(1:4, k)*df(4, k)
        r5 = r5 + wp(1:4, k)*df(5, k)
      end do
      r(1:4, 1) = r1
      r(1:4, 2) = r2
      r(1:4, 3) = r3
      r(1:4, 4) = r4
      r(1:4, 5) = r5
    end if
    m(1:4, 1) = m1
    m(1:4, 2) = m2
    m(1:2, 3) = 0.0_dp
    m(3:4, 3) = m3
    m(1:2, 4) = 0.0_dp
    m(3:4, 4) = m4
  end subroutine moments_4_fused

  !> moments_nb with the compile-time size nb = 4, one column at a time with the k loop
  !> innermost so that the column's accumulators stay in registers: columns 1..nb/2 in full,
  !> columns nb/2+1..nb over rows lo..nb only, lo = nb/2+1 or nb/2 so that the count is even for
  !> 2-wide vectors (the lower triangle needs no more; rows above it are computed, not read).  Every lower-triangle entry and
  !> every r(a, f) is the same sum of the same products as in moments_nb.
  pure subroutine moments_4(nf, nn, ld, p, wp, ldf, df, m, r)
    integer, parameter :: nb = 4, nh = nb/2, lo = nh + 1 - mod(nb - nh, 2)
    integer, intent(in) :: nf, nn, ld, ldf
    real(dp), intent(in) :: p(nbx, ld), wp(nbx, ld), df(ldf, *)
    real(dp), intent(out) :: m(nbx, nbx), r(nbx, *)
    integer :: k, b, f
    real(dp) :: acc(nb), acc2(nb - lo + 1)

    do b = 1, nh
      acc = 0.0_dp
      do k = 1, nn
        acc = acc + wp(1:nb, k)*p(b, k)
      end do
      m(1:nb, b) = acc
    end do
    do b = nh + 1, nb
      acc2 = 0.0_dp
      do k = 1, nn
        acc2 = acc2 + wp(lo:nb, k)*p(b, k)
      end do
      m(1:lo - 1, b) = 0.0_dp
      m(lo:nb, b) = acc2
    end do
    do f = 1, nf
      acc = 0.0_dp
      do k = 1, nn
        acc = acc + wp(1:nb, k)*df(f, k)
      end do
      r(1:nb, f) = acc
    end do
  end subroutine moments_4

  !> moments_nb with the compile-time size nb = 6, one column at a time with the k loop
  !> innermost so that the column's accumulators stay in registers: columns 1..nb/2 in full,
  !> columns nb/2+1..nb over rows lo..nb only, lo = nb/2+1 or nb/2 so that the count is even for
  !> 2-wide vectors (the lower triangle needs no more; rows above it are computed, not read).  Every lower-triangle entry and
  !> every r(a, f) is the same sum of the same products as in moments_nb.
  pure subroutine moments_6(nf, nn, ld, p, wp, ldf, df, m, r)
    integer, parameter :: nb = 6, nh = nb/2, lo = nh + 1 - mod(nb - nh, 2)
    integer, intent(in) :: nf, nn, ld, ldf
    real(dp), intent(in) :: p(nbx, ld), wp(nbx, ld), df(ldf, *)
    real(dp), intent(out) :: m(nbx, nbx), r(nbx, *)
    integer :: k, b, f
    real(dp) :: acc(nb), acc2(nb - lo + 1)

    do b = 1, nh
      acc = 0.0_dp
      do k = 1, nn
        acc = acc + wp(1:nb, k)*p(b, k)
      end do
      m(1:nb, b) = acc
    end do
    do b = nh + 1, nb
      acc2 = 0.0_dp
      do k = 1, nn
        acc2 = acc2 + wp(lo:nb, k)*p(b, k)
      end do
      m(1:lo - 1, b) = 0.0_dp
      m(lo:nb, b) = acc2
    end do
    do f = 1, nf
      acc = 0.0_dp
      do k = 1, nn
        acc = acc + wp(1:nb, k)*df(f, k)
      end do
      r(1:nb, f) = acc
    end do
  end subroutine moments_6

  !> moments_nb with the compile-time size nb = 10, one column at a time with the k loop
  !> innermost so that the column's accumulators stay in registers: columns 1..nb/2 in full,
  !> columns nb/2+1..nb over rows lo..nb only, lo = nb/2+1 or nb/2 so that the count is even for
  !> 2-wide vectors (the lower triangle needs no more; rows above it are computed, not read).  Every lower-triangle entry and
  !> every r(a, f) is the same sum of the same products as in moments_nb.
  pure subroutine moments_10(nf, nn, ld, p, wp, ldf, df, m, r)
    integer, parameter :: nb = 10, nh = nb/2, lo = nh + 1 - mod(nb - nh, 2)
    integer, intent(in) :: nf, nn, ld, ldf
    real(dp), intent(in) :: p(nbx, ld), wp(nbx, ld), df(ldf, *)
    real(dp), intent(out) :: m(nbx, nbx), r(nbx, *)
    integer :: k, b, f
    real(dp) :: acc(nb), acc2(nb - lo + 1)

    do b = 1, nh
      acc = 0.0_dp
      do k = 1, nn
        acc = acc + wp(1:nb, k)*p(b, k)
      end do
      m(1:nb, b) = acc
    end do
    do b = nh + 1, nb
      acc2 = 0.0_dp
      do k = 1, nn
        acc2 = acc2 + wp(lo:nb, k)*p(b, k)
      end do
      m(1:lo - 1, b) = 0.0_dp
      m(lo:nb, b) = acc2
    end do
    do f = 1, nf
      acc = 0.0_dp
      do k = 1, nn
        acc = acc + wp(1:nb, k)*df(f, k)
      end do
      r(1:nb, f) = acc
    end do
  end subroutine moments_10

  !> Factor the moment matrix m0 (lower triangle, basis of `order`) into m, dsc: the order used
  !> is `order`, else 1 when order fails the condition test (the leading (ndim+1) block of the
  !> same matrix); used_order = 0 when even first order fails.
  pure subroutine factor_moments(ndim, order, m0, rcond_min, m, dsc, used_order, rcond)
    integer, intent(in) :: ndim, order
    real(dp), intent(in) :: m0(nbx, nbx), rcond_min
    real(dp), intent(out) :: m(nbx, nbx), dsc(nbx)
    integer, intent(out) :: used_order
    real(dp), intent(out) :: rcond
    integer :: nb, ord
    logical :: ok

    ord = order
    do
      nb = nbasis(ndim, ord)
      m(:, 1:nb) = m0(:, 1:nb)          ! one contiguous copy (spd_factor reads the lower part)
      call spd_factor(nb, nbx, m, dsc, rcond, ok)
      if (ok .and. rcond >= rcond_min) exit
      if (ord == 1) then
        used_order = 0
        return
      end if
      ord = 1
    end do
    used_order = ord
  end subroutine factor_moments

  !> Weighted least-squares fit of nf fields df(1:nf, 1:nn) at one particle from its packed rows
  !> p, wp (gather).  Returns the coefficients coef(1:nb, :) of the order actually used
  !> (coefficients above it are zero), used_order (0 = failed) and the condition estimate.
  pure subroutine fit_particle(ndim, order, nn, ld, p, wp, nf, ldf, df, rcond_min, coef, used_order, rcond)
    integer, intent(in) :: ndim, order, nn, ld, nf, ldf
    real(dp), intent(in) :: p(nbx, ld), wp(nbx, ld), df(ldf, ld), rcond_min
    real(dp), intent(out) :: coef(nbx, nf)
    integer, intent(out) :: used_order
    real(dp), intent(out) :: rcond
    integer :: nb
    real(dp) :: m0(nbx, nbx), m(nbx, nbx), dsc(nbx)

    nb = nbasis(ndim, order)
    call moments(nb, nf, nn, ld, p, wp, ldf, df, m0, coef)
    call factor_moments(ndim, order, m0, rcond_min, m, dsc, used_order, rcond)
    if (used_order == 0) then
      coef = 0.0_dp
      return
    end if
    nb = nbasis(ndim, used_order)
    coef(nb + 1:, :) = 0.0_dp
    call spd_solve(nb, nbx, m, dsc, nf, nbx, coef)
  end subroutine fit_particle

  !> GPM fits of nf fields f(nf, ntot) at the nloc local particles: value (the fitted value at
  !> the particle), gradient and Laplacian (zero at first order).  Used for the first-order GPM
  !> average that smooths initial discontinuities (sec. 5), for tests, and later for b.
  subroutine gpm_fit_fields(ndim, ntot, nloc, order, pos, mass, h, wcut, nf, f, nnz, offsets, indices, &
                            rcond_min, value, grad, lap, nfall, nfail)
    integer, intent(in) :: ndim, ntot, nloc, order, nf
    integer(i8), intent(in) :: nnz
    real(dp), intent(in) :: pos(ndim, ntot), mass(ntot), h(ntot), wcut, f(nf, ntot), rcond_min
    integer(i8), intent(in) :: offsets(nloc + 1)
    integer(i4), intent(in) :: indices(nnz)
    real(dp), intent(out) :: value(nf, nloc), grad(ndim, nf, nloc), lap(nf, nloc)
    integer, intent(out) :: nfall, nfail
    integer :: ld, i, nn, q, d, k, uo, nb1
    integer, allocatable :: jl(:)
    real(dp), allocatable :: w(:), r2l(:), df(:, :), p(:, :), wp(:, :)
    real(dp) :: coef(nbx, nf), rc

    ld = max_row(nloc, offsets)
    allocate (jl(ld), w(ld), r2l(ld), df(nf, ld), p(nbx, ld), wp(nbx, ld))
    nfall = 0
    nfail = 0
    nb1 = ndim + 1
    do i = 1, nloc
      call gather(ndim, ntot, order, i, pos, mass, h(i), wcut, offsets(i), offsets(i + 1), indices, ld, nn, &
                  jl, r2l, w, p, wp)
      do k = 1, nn
        df(1:nf, k) = f(1:nf, jl(k)) - f(1:nf, i)
      end do
      call fit_particle(ndim, order, nn, ld, p, wp, nf, nf, df, rcond_min, coef, uo, rc)
      if (uo < order) nfall = nfall + 1
      if (uo == 0) nfail = nfail + 1
      do q = 1, nf
        value(q, i) = f(q, i) + coef(1, q)
        do d = 1, ndim
          grad(d, q, i) = coef(1 + d, q)/h(i)
        end do
        lap(q, i) = 0.0_dp
        if (uo >= 2) lap(q, i) = 2.0_dp*sum(coef(nb1 + 1:nb1 + ndim, q))/(h(i)*h(i))
      end do
    end do
  end subroutine gpm_fit_fields

  !> GPM (M)HD right-hand sides for the nrow local particles rows(1:nrow) (indices in 1..nloc;
  !> all of them, or the active ones of individual time steps), see the module header.
  !> pos, vel, mass, rho, pres, cs, h cover local particles and ghosts (ntot); the CSR lists
  !> hold each local particle's neighbours within at least h_i (a list with a skin is fine).
  !> The outputs are compact: column k belongs to particle rows(k).
  !> Outputs: acc (dv/dt), drho (drho/dt), de (de/dt, e the specific internal energy), divv;
  !> for the time step: snn (distance to the nearest other particle), vrel (speed relative to
  !> it), nneigh (neighbours within h_i, self excluded); fit statistics nfall, nfail.
  !> MHD (nbf = ndim; nbf = 0 is hydrodynamics and costs nothing more): the field b(nbf, ntot)
  !> in Gaussian units adds nbf right-hand sides to the same factored fit, and with the fitted
  !> gradients at particle i (eqs. 6-7, 17; (curl b) x b = (b.grad) b - grad(b^2/2)):
  !>   dv_d/dt += sum_e b_e (d_e b_d - d_d b_e)/(4 pi rho_i),
  !>   db_d/dt  = sum_e b_e d_e v_d - b_d div v,   divb = sum_d d_d b_d.
  !> Explicit viscosity and resistivity (sec. 3.2.2; nu, eta >= 0, used at order >= 2 only, where
  !> the fit has second derivatives): dv/dt += nu lap v, db/dt += eta lap b, with the heating that
  !> keeps the total energy, de/dt += nu |grad v|^2 + eta |grad b|^2/(4 pi rho) (the dissipation
  !> rates of the two terms in a periodic box: int v.lap v = -int |grad v|^2).
  !> Residual stabilisation of that Laplacian (lstab = gamma > 0; beyond the paper): the
  !> least-squares Laplacian has positive eigenvalues on modes the fit cannot represent
  !> (+0.47/h^2 on the lattice, +0.2/h^2 on pseudo-random particles at order 2: the paper's
  !> "slowly growing instability" of real viscosity, at rate ~0.5 nu/h^2), so the field also
  !> relaxes toward its fitted value, dv/dt += gamma nu/h^2 (vhat - v), db/dt += gamma eta/h^2
  !> (bhat - b), with the fit damping's heating (each particle's total energy kept).  vhat - v is
  !> O((kh)^(order+2)) on a resolved field, so the rate of a resolved wave changes at O((kh)^2)
  !> relative (5e-4 at k h = 0.63, gamma = 1), while gamma >= 0.5 leaves no growing mode on the
  !> lattice, pseudo-random or random particles (README "Explicit viscosity and resistivity").
  !> Balsara switch (vswitch = 1; Balsara 1995, as in Phantom and GADGET-2): the viscous pressure's
  !> force and heating at particle i are scaled by f_i = |div v|/(|div v| + |curl v| + 1e-4 c_i/h_i)
  !> from the fitted velocity gradient, so that shear (a vortex) is not damped; vswitch = 0 is the
  !> paper's viscosity.
  !> Fit damping (cdamp > 0; beyond the paper): v and b relax toward their own fitted values,
  !>   dv/dt += g_i (vhat_i - v_i),  db/dt += g_i (bhat_i - b_i),  g_i = cdamp vsig_i/h_i,
  !> vsig_i = (c_i^2 + b_i^2/(4 pi rho_i))^(1/2), vhat_i - v_i = coef(1, .), the constant term of
  !> the same fit (zero extra work), with the heating de/dt -= g_i (v.(vhat - v) + b.(bhat - b)/(4 pi rho))
  !> that keeps each particle's total energy.  The fit reproduces polynomials of its order, so a
  !> resolved field is damped at O((kh)^(2 order + 2)) while the particle noise the fit cannot
  !> represent is damped at O(g): the modes through which the fitted (non-antisymmetric)
  !> gradient grows on disordered particles.  cdamp = 0 is the paper's scheme.
  subroutine gpm_hydro(ndim, ntot, nloc, order, pos, vel, mass, rho, pres, cs, h, wcut, nbf, b, nnz, offsets, &
                       indices, nrow, rows, alpha, beta, eps, rcond_min, nu, eta, vswitch, cdamp, lstab, acc, drho, &
                       de, divv, db, divb, snn, vrel, nneigh, nfall, nfail)
    integer, intent(in) :: ndim, ntot, nloc, order, nbf, vswitch, nrow
    integer(i4), intent(in) :: rows(nrow)
    integer(i8), intent(in) :: nnz
    real(dp), intent(in) :: pos(ndim, ntot), vel(ndim, ntot), mass(ntot), rho(ntot), pres(ntot), cs(ntot), h(ntot)
    real(dp), intent(in) :: wcut, b(nbf, ntot)
    integer(i8), intent(in) :: offsets(nloc + 1)
    integer(i4), intent(in) :: indices(nnz)
    real(dp), intent(in) :: alpha, beta, eps, rcond_min, nu, eta, cdamp, lstab
    real(dp), intent(out) :: acc(ndim, nrow), drho(nrow), de(nrow), divv(nrow), snn(nrow), vrel(nrow)
    real(dp), intent(out) :: db(nbf, nrow), divb(nrow)
    integer(i4), intent(out) :: nneigh(nrow)
    integer, intent(out) :: nfall, nfail
    integer, parameter :: ldf = 3 + 2 + 3
    integer :: ld, i, j, nn, k, d, e, uo, nf, kmin, ib, nb1, kr
    logical :: dissipate
    integer, allocatable :: jl(:)
    real(dp), allocatable :: w(:), r2l(:), df(:, :), p(:, :), wp(:, :), rsl(:), csl(:), vdl(:)
    real(dp) :: coef(nbx, ldf), rc, hi, dd, vdotr, qij, qbar, r2min, dv2, soft2, wsum, lor, s, fq, dv, cv
    real(dp) :: g, gv, gb, b2

    if (nbf /= 0 .and. nbf /= ndim) error stop "gpm_hydro: nbf must be 0 or ndim"
    nf = ndim + 2 + nbf  ! fields: P, q, v_1..v_ndim, b_1..b_nbf
    ib = ndim + 2        ! column of b_d is ib + d
    nb1 = ndim + 1       ! the squares' coefficients c_dd are nb1 + d (see basis_point)
    dissipate = order >= 2 .and. (nu > 0.0_dp .or. eta > 0.0_dp)
    ld = max_row(nloc, offsets)
    allocate (jl(ld), w(ld), r2l(ld), df(ldf, ld), p(nbx, ld), wp(nbx, ld), rsl(ld), csl(ld), vdl(ld))
    nfall = 0
    nfail = 0
    do kr = 1, nrow
      i = rows(kr)
      hi = h(i)
      call gather(ndim, ntot, order, i, pos, mass, hi, wcut, offsets(i), offsets(i + 1), indices, ld, nn, &
                  jl, r2l, w, p, wp)
      soft2 = 0.25_dp*(eps*hi)**2
      r2min = huge(1.0_dp)
      kmin = 0
      nneigh(kr) = 0
      if (ndim == 3 .and. nbf == 0) then
        ! 3-D hydrodynamics: the same values in three passes, so that the arithmetic (a division
        ! per neighbour) is vectorised: the gathers through j; the viscous pressure, with D_ij
        ! replaced by 0 for receding pairs (merge of two computed values, which gcc keeps
        ! branch-free), which gives q = rho (-alpha h c 0 + beta h^2 0 0) = +0 for alpha, beta >= 0,
        ! the general loop's value (and a NaN D, 0/0 for the self pair when eps = 0, gives 0 too);
        ! the neighbour count and the nearest neighbour, in row order
        do k = 1, nn
          j = jl(k)
          df(1, k) = pres(j) - pres(i)
          df(3, k) = vel(1, j) - vel(1, i)
          df(4, k) = vel(2, j) - vel(2, i)
          df(5, k) = vel(3, j) - vel(3, i)
          rsl(k) = rho(i) + rho(j)
          csl(k) = cs(i) + cs(j)
          vdl(k) = 0.0_dp + df(3, k)*p(2, k) + df(4, k)*p(3, k) + df(5, k)*p(4, k)
        end do
        do k = 1, nn                     ! contiguous arrays only: vectorised
          dd = hi*vdl(k)/(r2l(k) + soft2)
          dd = merge(dd, 0.0_dp, dd < 0.0_dp)
          vdl(k) = 0.5_dp*rsl(k)*(-alpha*hi*0.5_dp*csl(k)*dd + beta*hi*hi*dd*dd)
        end do
        do k = 1, nn
          df(2, k) = vdl(k)
          if (jl(k) /= i .and. r2l(k) > 0.0_dp) then
            nneigh(kr) = nneigh(kr) + 1
            if (r2l(k) < r2min) then
              r2min = r2l(k)
              kmin = k
            end if
          end if
        end do
      else
        do k = 1, nn
          j = jl(k)
          df(1, k) = pres(j) - pres(i)
          vdotr = 0.0_dp
          do d = 1, ndim
            df(2 + d, k) = vel(d, j) - vel(d, i)
            vdotr = vdotr + df(2 + d, k)*p(1 + d, k)
          end do
          ! (v_i - v_j).(x_i - x_j) = (v_j - v_i).(x_j - x_i) = h_i * sum(dv*u)
          do d = 1, nbf
            df(ib + d, k) = b(d, j) - b(d, i)
          end do
          dd = hi*vdotr/(r2l(k) + soft2)
          ! q_ij of an approaching pair, else 0: evaluated always and selected (no branch on the
          ! sign of dd, which is unpredictable; the value is the same)
          qij = 0.5_dp*(rho(i) + rho(j))*(-alpha*hi*0.5_dp*(cs(i) + cs(j))*dd + beta*hi*hi*dd*dd)
          df(2, k) = select_or_zero(qij, dd < 0.0_dp)
          if (j /= i .and. r2l(k) > 0.0_dp) then
            nneigh(kr) = nneigh(kr) + 1
            if (r2l(k) < r2min) then
              r2min = r2l(k)
              kmin = k
            end if
          end if
        end do
      end if
      call fit_particle(ndim, order, nn, ld, p, wp, nf, ldf, df, rcond_min, coef, uo, rc)
      if (uo < order) nfall = nfall + 1
      if (uo == 0) nfail = nfail + 1
      qbar = 0.0_dp
      wsum = 0.0_dp
      do k = 1, nn
        qbar = qbar + w(k)*df(2, k)
        wsum = wsum + w(k)
      end do
      qbar = qbar/wsum
      fq = 1.0_dp
      if (vswitch == 1) then       ! coef(1 + e, 2 + d) = h_i d_e v_d
        dv = 0.0_dp
        do d = 1, ndim
          dv = dv + coef(1 + d, 2 + d)
        end do
        if (ndim == 2) then
          cv = abs(coef(2, 4) - coef(3, 3))
        else if (ndim == 3) then
          cv = sqrt((coef(3, 5) - coef(4, 4))**2 + (coef(4, 3) - coef(2, 5))**2 + (coef(2, 4) - coef(3, 3))**2)
        else
          cv = 0.0_dp
        end if
        fq = abs(dv)/(abs(dv) + cv + 1.0e-4_dp*cs(i))
        qbar = fq*qbar
      end if
      divv(kr) = 0.0_dp
      do d = 1, ndim
        acc(d, kr) = -(coef(1 + d, 1) + fq*coef(1 + d, 2))/(hi*rho(i))
        divv(kr) = divv(kr) + coef(1 + d, 2 + d)/hi
      end do
      drho(kr) = -rho(i)*divv(kr)
      de(kr) = -(pres(i) + qbar)/rho(i)*divv(kr)
      divb(kr) = 0.0_dp
      if (nbf > 0) then            ! coef(1 + e, ib + d) = h_i d_e b_d, coef(1 + e, 2 + d) = h_i d_e v_d
        do d = 1, ndim
          lor = 0.0_dp
          s = 0.0_dp
          do e = 1, ndim
            lor = lor + b(e, i)*(coef(1 + e, ib + d) - coef(1 + d, ib + e))
            s = s + b(e, i)*coef(1 + e, 2 + d)
          end do
          acc(d, kr) = acc(d, kr) + lor/(4.0_dp*pi*hi*rho(i))
          db(d, kr) = s/hi - b(d, i)*divv(kr)
          divb(kr) = divb(kr) + coef(1 + d, ib + d)/hi
        end do
      end if
      if (dissipate .and. uo >= 2) then  ! lap f = 2 sum_d c_dd / h^2, |grad f|^2 = sum_e c_(1+e)^2 / h^2
        do d = 1, ndim
          acc(d, kr) = acc(d, kr) + nu*2.0_dp*sum(coef(nb1 + 1:nb1 + ndim, 2 + d))/(hi*hi)
          de(kr) = de(kr) + nu*sum(coef(2:1 + ndim, 2 + d)**2)/(hi*hi)
        end do
        do d = 1, nbf
          db(d, kr) = db(d, kr) + eta*2.0_dp*sum(coef(nb1 + 1:nb1 + ndim, ib + d))/(hi*hi)
          de(kr) = de(kr) + eta*sum(coef(2:1 + ndim, ib + d)**2)/(4.0_dp*pi*rho(i)*hi*hi)
        end do
      end if
      ! relaxation toward the fitted value, coef(1, .) = fitted value - own value, at gv (v) and
      ! gb (b): the Laplacian's residual stabilisation and the fit damping add their rates
      gv = 0.0_dp
      gb = 0.0_dp
      if (dissipate .and. uo >= 2 .and. lstab > 0.0_dp) then
        gv = lstab*nu/(hi*hi)
        gb = lstab*eta/(hi*hi)
      end if
      if (cdamp > 0.0_dp .and. uo > 0) then
        b2 = 0.0_dp
        do d = 1, nbf
          b2 = b2 + b(d, i)**2
        end do
        g = cdamp*sqrt(cs(i)**2 + b2/(4.0_dp*pi*rho(i)))/hi
        gv = gv + g
        gb = gb + g
      end if
      if (gv > 0.0_dp .or. gb > 0.0_dp) then
        do d = 1, ndim
          acc(d, kr) = acc(d, kr) + gv*coef(1, 2 + d)
          de(kr) = de(kr) - gv*vel(d, i)*coef(1, 2 + d)
        end do
        do d = 1, nbf
          db(d, kr) = db(d, kr) + gb*coef(1, ib + d)
          de(kr) = de(kr) - gb*b(d, i)*coef(1, ib + d)/(4.0_dp*pi*rho(i))
        end do
      end if
      if (kmin > 0) then
        snn(kr) = sqrt(r2min)
        dv2 = 0.0_dp
        do d = 1, ndim
          dv2 = dv2 + df(2 + d, kmin)**2
        end do
        vrel(kr) = sqrt(dv2)
      else
        snn(kr) = hi
        vrel(kr) = 0.0_dp
      end if
    end do
  end subroutine gpm_hydro

  !> Gradient operators of the GPM fits, for the conservative form: the fitted gradient of
  !> particle i is linear in its neighbours' differences,
  !>   grad f_i = sum_j G_ij (f_j - f_i),  G_ij = (w_ij/h_i) B_i phi(u_ij),
  !> with B_i(1:nb, d) = row 1+d of M_i^-1 (M_i the moment matrix, w_ij = m_j W(r_ij, h_i),
  !> u_ij = (x_j - x_i)/h_i).  bop(:, :, i) = B_i for the nloc local particles; columns above the
  !> order a fallback used are zero, and a failed fit gives B_i = 0.
  !> Only the particles rows(1:nrow) (compact: bop(:, :, k) is particle rows(k)).
  subroutine gpm_operators(ndim, ntot, nloc, order, pos, mass, h, wcut, nnz, offsets, indices, nrow, rows, &
                           rcond_min, nbo, bop, nfall, nfail, nf, f, grad)
    integer, intent(in) :: ndim, ntot, nloc, order, nbo, nrow, nf
    integer(i8), intent(in) :: nnz
    real(dp), intent(in) :: pos(ndim, ntot), mass(ntot), h(ntot), wcut, rcond_min, f(nf, ntot)
    integer(i8), intent(in) :: offsets(nloc + 1)
    integer(i4), intent(in) :: indices(nnz), rows(nrow)
    real(dp), intent(out) :: bop(nbo, ndim, nrow), grad(ndim, nf, nrow)
    integer, intent(out) :: nfall, nfail
    integer :: ld, i, nn, d, uo, nb, kr, e, a, l
    integer, allocatable :: jl(:)
    real(dp), allocatable :: w(:), r2l(:), p(:, :), wp(:, :)
    real(dp) :: m0(nbx, nbx), m(nbx, nbx), dsc(nbx), rhs(nbx, 3), rc, nodf(1, 1), rf(nbx), t

    ld = max_row(nloc, offsets)
    allocate (jl(ld), w(ld), r2l(ld), p(nbx, ld), wp(nbx, ld))
    nfall = 0
    nfail = 0
    nodf = 0.0_dp
    do kr = 1, nrow
      i = rows(kr)
      call gather(ndim, ntot, order, i, pos, mass, h(i), wcut, offsets(i), offsets(i + 1), indices, ld, nn, &
                  jl, r2l, w, p, wp)
      call moments(nbasis(ndim, order), 0, nn, ld, p, wp, 1, nodf, m0, rhs)
      call factor_moments(ndim, order, m0, rcond_min, m, dsc, uo, rc)
      if (uo < order) nfall = nfall + 1
      bop(:, :, kr) = 0.0_dp
      if (nf > 0) grad(:, :, kr) = 0.0_dp
      if (uo == 0) then
        nfail = nfail + 1
        cycle
      end if
      nb = nbasis(ndim, uo)
      rhs(1:nb, 1:ndim) = 0.0_dp
      do d = 1, ndim
        rhs(1 + d, d) = 1.0_dp
      end do
      call spd_solve(nb, nbx, m, dsc, ndim, nbx, rhs)
      bop(1:nb, 1:ndim, kr) = rhs(1:nb, 1:ndim)
      ! the fields' gradients through the same operator: grad_d f_e = sum_j G_kj,d (f_e,j - f_e,k)
      ! = B(:, d).sum_j w_j phi_j (f_e,j - f_e,k)/h, from this fit's weights (no second gather)
      do e = 1, nf
        rf(1:nb) = 0.0_dp
        do l = 1, nn
          t = f(e, jl(l)) - f(e, i)
          do a = 1, nb
            rf(a) = rf(a) + wp(a, l)*t
          end do
        end do
        do d = 1, ndim
          grad(d, e, kr) = dot_product(bop(1:nb, d, kr), rf(1:nb))/h(i)
        end do
      end do
    end do
  end subroutine gpm_operators

  !> G = (w/h) B phi(u) for one pair: the weight w of the neighbour, h and B of the particle
  !> whose fit it is, u the neighbour's scaled offset.
  pure subroutine pair_operator(ndim, order, nbo, bop, u, wh, g)
    integer, intent(in) :: ndim, order, nbo
    real(dp), intent(in) :: bop(nbo, ndim), u(1, ndim), wh
    real(dp), intent(out) :: g(3)
    real(dp) :: phi(nbx)
    integer :: d

    if (nbo == ndim + 1) then                  ! first order: phi = (1, u)
      do d = 1, ndim
        g(d) = wh*(bop(1, d) + dot_product(bop(2:nbo, d), u(1, 1:ndim)))
      end do
      return
    end if
    call basis_point(ndim, order, u(1, 1:ndim), phi)
    do d = 1, ndim
      g(d) = wh*dot_product(bop(1:nbo, d), phi(1:nbo))
    end do
  end subroutine pair_operator

  !> GPM hydrodynamics in conservative form for the nloc local particles.  The continuity and
  !> energy equations keep the fitted divergence, div v_k = sum_j G_kj.(v_j - v_k); the
  !> pressure force is its negative adjoint, so that momentum and total energy are conserved
  !> pair by pair (a compatible discretisation; cf. the IAD0 SPH of Garcia-Senz et al. 2012 and
  !> Rosswog 2015, here with the GPM operators G of gpm_operators):
  !>   m_k dv_k/dt = sum_j (A_jk - A_kj),  m_k de_k/dt = -sum_j A_kj.(v_j - v_k),
  !>   A_kj = (P_k + q_kj/2) V_k G_kj,  V_k = m_k/rho_k,  drho_k/dt = -rho_k div v_k,
  !> with q_kj the viscous pressure of eqs. (14)-(16) evaluated with h_k (as in gpm_hydro).  On a
  !> symmetric neighbourhood G_jk = -(V_k/V_j)G_kj and the force is -V_k sum_j (P_k + P_j + q) G_kj,
  !> i.e. each pair's pressure raised by q as in the gradient form.  bop covers local particles
  !> and ghosts (ntot); the CSR list must be the symmetric one (r_kj < max(h_k, h_j) at least).
  !> MHD (nbf = ndim; 0 for hydrodynamics): the stress -P I becomes -P I + M, with the Maxwell
  !> stress M = (b b - |b|^2/2 I)/(4 pi) (Gaussian units), through the same adjoint:
  !>   A_kj = V_k ((P_k + q_kj/2) G_kj - M_k G_kj),
  !> so momentum is conserved pair by pair; the induction uses the same fitted gradient,
  !>   db_k/dt = sum_j (b_k.G_kj)(v_j - v_k) - b_k div v_k,  divb_k = sum_j G_kj.(b_j - b_k),
  !> and the heating keeps the pressure part of A only: the work of M goes to the magnetic
  !> energy V b^2/(8 pi), whose rate from the induction is V_k M_k : grad v_k, so kinetic +
  !> thermal + magnetic energy is conserved by the semi-discrete equations.
  !> Balanced variant (nlam = ndim; 0 is the plain form above): every pair vector V_k G_kj of the
  !> symmetric list becomes D_kj = V_k G_kj + c_kj and D_jk = V_j G_jk - c_kj, c_kj = s_kj
  !> (lam_j - lam_k)/2 with the symmetric pair weight s_kj of balance_weight and lam the solution of
  !> the graph-Laplacian system of gpm_balance_residual / gpm_balance_apply, so that
  !> sum_j (D_kj - D_jk) = 0 at every particle: a uniform pressure or Maxwell stress then exerts no
  !> force on any arrangement, while the pair structure (momentum and energy conservation) is
  !> kept.  The continuity, energy and induction equations use the same D (the divergence is no
  !> longer exactly the fitted one: the price of the balance).
  subroutine gpm_hydro_conservative(ndim, ntot, nloc, order, pos, vel, mass, rho, pres, cs, h, wcut, nbo, bop, &
                                    nbf, b, nlam, lam, ngv, gv, nnz, offsets, indices, nrow, rows, alpha, beta, &
                                    eps, acc, drho, de, divv, db, divb, snn, vrel, nneigh)
    integer, intent(in) :: ndim, ntot, nloc, order, nbo, nbf, nlam, ngv, nrow
    integer(i4), intent(in) :: rows(nrow)
    integer(i8), intent(in) :: nnz
    real(dp), intent(in) :: pos(ndim, ntot), vel(ndim, ntot), mass(ntot), rho(ntot), pres(ntot), cs(ntot), h(ntot)
    real(dp), intent(in) :: wcut
    real(dp), intent(in) :: bop(nbo, ndim, ntot), b(nbf, ntot), lam(nlam, ntot), gv(ngv, ntot)
    integer(i8), intent(in) :: offsets(nloc + 1)
    integer(i4), intent(in) :: indices(nnz)
    real(dp), intent(in) :: alpha, beta, eps
    real(dp), intent(out) :: acc(ndim, nrow), drho(nrow), de(nrow), divv(nrow), snn(nrow), vrel(nrow)
    real(dp), intent(out) :: db(nbf, nrow), divb(nrow)
    integer(i4), intent(out) :: nneigh(nrow)
    integer :: k, j, d, kmin, kr
    integer(i8) :: kk
    real(dp) :: dx(3), dv(3), g(3), f(3), a(3), u(1, 3), r2, hk, hj, vdotr, vq, dd, q, heat, div, r2min, &
                vk, vj, ck, wk, wj, bk(3), bb2k, bg, sdb(3), dvb, c(3), sw, qk, qj, bc, bjc

    if (nbf /= 0 .and. nbf /= ndim) error stop "gpm_hydro_conservative: nbf must be 0 or ndim"
    if (nlam /= 0 .and. nlam /= ndim) error stop "gpm_hydro_conservative: nlam must be 0 or ndim"
    if (ngv /= 0 .and. ngv /= ndim*ndim) error stop "gpm_hydro_conservative: ngv must be 0 or ndim**2"
    if (ndim == 3 .and. nbo == 4 .and. nbf == 0 .and. nlam == 0) then   ! the common case, same bits
      call cons_hydro_3d1(ntot, nloc, pos, vel, mass, rho, pres, cs, h, wcut, bop, ngv, gv, offsets, indices, &
                          nrow, rows, alpha, beta, eps, acc, drho, de, divv, snn, vrel, nneigh)
      divb = 0.0_dp
      return
    end if
    bk = 0.0_dp
    do kr = 1, nrow
      k = rows(kr)
      hk = h(k)
      vk = mass(k)/rho(k)
      f = 0.0_dp
      heat = 0.0_dp
      div = 0.0_dp
      sdb = 0.0_dp
      dvb = 0.0_dp
      if (nbf > 0) bk(1:ndim) = b(:, k)
      bb2k = 0.5_dp*dot_product(bk(1:ndim), bk(1:ndim))
      r2min = huge(1.0_dp)
      kmin = 0
      nneigh(kr) = 0
      do kk = offsets(k) + 1, offsets(k + 1)
        j = indices(kk) + 1
        if (j == k) cycle
        r2 = 0.0_dp
        do d = 1, ndim
          dx(d) = pos(d, j) - pos(d, k)
          r2 = r2 + dx(d)*dx(d)
        end do
        hj = h(j)
        if (r2 >= hk*hk .and. r2 >= hj*hj) cycle  ! a skin entry
        vdotr = 0.0_dp
        do d = 1, ndim
          dv(d) = vel(d, j) - vel(d, k)
          vdotr = vdotr + dx(d)*dv(d)
        end do
        vq = vdotr                               ! the viscosity's approach
        if (ngv > 0) vq = reconstructed_approach(ndim, vdotr, dx(1:ndim), gv(:, k), gv(:, j))
        ck = 0.5_dp*(cs(k) + cs(j))
        wk = exp(-4.0_dp*r2/(hk*hk)) - wcut
        if (r2 < hk*hk) then                     ! j in k's fit: A_kj
          u(1, 1:ndim) = dx(1:ndim)/hk
          call pair_operator(ndim, order, nbo, bop(:, :, k), u, mass(j)*wk/hk, g)
          dd = vq/(r2 + 0.25_dp*(eps*hk)**2)
          q = merge(0.5_dp*(rho(k) + rho(j))*(-alpha*hk*ck*dd + beta*hk*hk*dd*dd), 0.0_dp, dd < 0.0_dp)
          a(1:ndim) = (pres(k) + 0.5_dp*q)*vk*g(1:ndim)
          f(1:ndim) = f(1:ndim) - a(1:ndim)
          div = div + dot_product(g(1:ndim), dv(1:ndim))
          heat = heat - dot_product(a(1:ndim), dv(1:ndim))
          if (nbf > 0) then                      ! - A_kj's magnetic part: + V_k M_k G_kj
            bg = dot_product(bk(1:ndim), g(1:ndim))
            f(1:ndim) = f(1:ndim) + vk*(bk(1:ndim)*bg - bb2k*g(1:ndim))/(4.0_dp*pi)
            sdb(1:ndim) = sdb(1:ndim) + bg*dv(1:ndim)
            dvb = dvb + dot_product(g(1:ndim), b(:, j) - b(:, k))
          end if
          if (r2 > 0.0_dp) then
            nneigh(kr) = nneigh(kr) + 1
            if (r2 < r2min) then
              r2min = r2
              kmin = j
            end if
          end if
        end if
        if (r2 < hj*hj) then                     ! k in j's fit: A_jk
          vj = mass(j)/rho(j)
          u(1, 1:ndim) = -dx(1:ndim)/hj
          wj = wk
          if (hj /= hk) wj = exp(-4.0_dp*r2/(hj*hj)) - wcut
          call pair_operator(ndim, order, nbo, bop(:, :, j), u, mass(k)*wj/hj, g)
          dd = vq/(r2 + 0.25_dp*(eps*hj)**2)
          q = merge(0.5_dp*(rho(k) + rho(j))*(-alpha*hj*ck*dd + beta*hj*hj*dd*dd), 0.0_dp, dd < 0.0_dp)
          f(1:ndim) = f(1:ndim) + (pres(j) + 0.5_dp*q)*vj*g(1:ndim)
          if (nbf > 0) then                      ! A_jk's magnetic part: - V_j M_j G_jk
            bg = dot_product(b(:, j), g(1:ndim))
            f(1:ndim) = f(1:ndim) - vj*(b(:, j)*bg - 0.5_dp*dot_product(b(:, j), b(:, j))*g(1:ndim))/(4.0_dp*pi)
          end if
        end if
        if (nlam > 0) then                       ! the balance: D_kj += c, D_jk -= c
          sw = balance_weight(r2, hk, hj, vk, mass(j)/rho(j))
          if (sw > 0.0_dp) then
            c(1:ndim) = 0.5_dp*sw*(lam(:, j) - lam(:, k))
            dd = vq/(r2 + 0.25_dp*(eps*hk)**2)
            qk = merge(0.5_dp*(rho(k) + rho(j))*(-alpha*hk*ck*dd + beta*hk*hk*dd*dd), 0.0_dp, dd < 0.0_dp)
            dd = vq/(r2 + 0.25_dp*(eps*hj)**2)
            qj = merge(0.5_dp*(rho(k) + rho(j))*(-alpha*hj*ck*dd + beta*hj*hj*dd*dd), 0.0_dp, dd < 0.0_dp)
            f(1:ndim) = f(1:ndim) - (pres(k) + 0.5_dp*qk + pres(j) + 0.5_dp*qj)*c(1:ndim)
            heat = heat - (pres(k) + 0.5_dp*qk)*dot_product(c(1:ndim), dv(1:ndim))
            div = div + dot_product(c(1:ndim), dv(1:ndim))/vk
            if (nbf > 0) then                    ! + (M_k + M_j) c
              bc = dot_product(bk(1:ndim), c(1:ndim))
              bjc = dot_product(b(:, j), c(1:ndim))
              f(1:ndim) = f(1:ndim) + (bk(1:ndim)*bc - bb2k*c(1:ndim) + b(:, j)*bjc &
                                       - 0.5_dp*dot_product(b(:, j), b(:, j))*c(1:ndim))/(4.0_dp*pi)
              sdb(1:ndim) = sdb(1:ndim) + bc*dv(1:ndim)/vk
              dvb = dvb + dot_product(c(1:ndim), b(:, j) - b(:, k))/vk
            end if
          end if
        end if
      end do
      acc(:, kr) = f(1:ndim)/mass(k)
      divv(kr) = div
      drho(kr) = -rho(k)*div
      de(kr) = heat/mass(k)
      divb(kr) = dvb
      if (nbf > 0) db(:, kr) = sdb(1:ndim) - bk(1:ndim)*div
      if (kmin > 0) then
        snn(kr) = sqrt(r2min)
        vrel(kr) = sqrt(sum((vel(:, kmin) - vel(:, k))**2))
      else
        snn(kr) = hk
        vrel(kr) = 0.0_dp
      end if
    end do
  end subroutine gpm_hydro_conservative

  !> gpm_hydro_conservative for the common case 3-D, first order (nbo = 4), hydrodynamics
  !> (nbf = 0), plain pair vectors (nlam = 0): the same operations on the same values in the same
  !> order for every sum, so the results are bit-identical to the general loop, restructured into
  !> passes over one particle's row so that no pass has a call or an unpredictable branch:
  !>   1. branch-free compaction of the entries inside max(h_k, h_j) (the skin entries dropped),
  !>   2. the weights exp(-4 r^2/h^2) - wcut (the only calls; glibc's scalar exp), and the
  !>      neighbours' data packed into contiguous arrays (the gathers through j),
  !>   3. every pair's terms (G_kj, q_kj, A_kj and A_jk) from the packed arrays: no gather, call
  !>      or branch, so gcc vectorises it (10 divisions per pair, 2 per SSE2 instruction).  Each
  !>      side is multiplied by its mask, 1 if r < h_k (r < h_j) else 0: a deselected term is
  !>      finite (r > 0 there), so it becomes +-0, and x - (+-0) = x, x + (+-0) = x for the sums,
  !>      which start at +0 and so are never -0 (the general loop skips the term: same bits).
  !>      q_kj = 0 for D_kj >= 0 comes from D_kj replaced by 0 (merge of two computed values,
  !>      which gcc keeps branch-free): rho (-alpha h c 0 + beta h^2 0 0) = +0 for alpha, beta >= 0,
  !>      the general loop's merge value; a NaN D (0/0: coincident particles, eps = 0) gives 0 too.
  !>   4. the sums over the row in row order, as in the general loop.
  !> vol = m/rho per particle is the same division as the general loop's m_j/rho_j.
  subroutine cons_hydro_3d1(ntot, nloc, pos, vel, mass, rho, pres, cs, h, wcut, bop, ngv, gv, offsets, indices, &
                            nrow, rows, alpha, beta, eps, acc, drho, de, divv, snn, vrel, nneigh)
    integer, intent(in) :: ntot, nloc, nrow, ngv
    integer(i4), intent(in) :: rows(nrow)
    real(dp), intent(in) :: pos(3, ntot), vel(3, ntot), mass(ntot), rho(ntot), pres(ntot), cs(ntot), h(ntot)
    real(dp), intent(in) :: wcut, bop(4, 3, ntot), gv(ngv, ntot)
    integer(i8), intent(in) :: offsets(nloc + 1)
    integer(i4), intent(in) :: indices(*)
    real(dp), intent(in) :: alpha, beta, eps
    real(dp), intent(out) :: acc(3, nrow), drho(nrow), de(nrow), divv(nrow), snn(nrow), vrel(nrow)
    integer(i4), intent(out) :: nneigh(nrow)
    ! columns of the packed neighbour data nd(:, c): offset dx, r^2, h_j, m_j w_k, m_k w_j, dv,
    ! dv.dx, the pair's mean sound speed and density, P_j V_j... (see pass 2), B_j
    integer, parameter :: cdx = 1, cr2 = 4, chj = 5, cwk = 6, cwj = 7, cdv = 8, cvd = 11, cck = 12, crk = 13, &
                          cpj = 14, cvj = 15, cbj = 16, cvq = 28, ncol = 28
    integer :: k, j, l, nn, ld, kmin, c, e, kr
    integer(i8) :: kk
    integer, allocatable :: jl(:)
    real(dp), allocatable :: nd(:, :), term(:, :), vol(:)
    real(dp) :: dx(3), bk(4, 3), r2, hk, hj, hk2, vdotr, dd, q, heat, div, r2min, vk, ck, wh, sk, pk, rk, pq, &
                dx1, dx2, dx3, dv1, dv2, dv3, u1, u2, u3, g1, g2, g3, a1, a2, a3, f1, f2, f3, rkj, wk, wj, mk, mj, mmk

    ld = max_row(nloc, offsets)
    allocate (jl(ld), nd(ld, ncol), term(ld, 8), vol(ntot))
    do l = 1, ntot
      vol(l) = mass(l)/rho(l)
    end do
    do kr = 1, nrow
      k = rows(kr)
      hk = h(k)
      hk2 = hk*hk
      vk = vol(k)
      pk = pres(k)
      rk = rho(k)
      mmk = mass(k)
      sk = 0.25_dp*(eps*hk)**2
      bk = bop(:, :, k)
      ! 1. compaction: slot nn + 1 is written always and kept when j /= k and r < max(h_k, h_j)
      nn = 0
      do kk = offsets(k) + 1, offsets(k + 1)
        j = indices(kk) + 1
        dx(1) = pos(1, j) - pos(1, k)
        dx(2) = pos(2, j) - pos(2, k)
        dx(3) = pos(3, j) - pos(3, k)
        r2 = 0.0_dp + dx(1)*dx(1) + dx(2)*dx(2) + dx(3)*dx(3)
        hj = h(j)
        jl(nn + 1) = j
        nd(nn + 1, cdx) = dx(1)
        nd(nn + 1, cdx + 1) = dx(2)
        nd(nn + 1, cdx + 2) = dx(3)
        nd(nn + 1, cr2) = r2
        nd(nn + 1, chj) = hj
        ! r < max(h_k, h_j) is the general loop's .not. (r2 >= h_k^2 .and. r2 >= h_j^2) for finite h;
        ! the self entry is the one j == k (integer arithmetic: no branch)
        nn = nn + merge(1, 0, r2 < max(hk2, hj*hj))*min(1, abs(j - k))
      end do
      ! 2. weights, w_k always (as the general loop), w_j where k is in j's fit and h_j /= h_k,
      ! and the packed neighbour data.  Not vectorised: gfortran would call glibc's 2-wide exp
      ! (libmvec), whose results differ from the scalar exp's in the last bit, on lanes that
      ! depend on the row's length
      !GCC$ novector
      do l = 1, nn
        j = jl(l)
        hj = nd(l, chj)
        r2 = nd(l, cr2)
        wk = exp(-4.0_dp*r2/(hk*hk)) - wcut
        wj = wk
        if (hj /= hk .and. r2 < hj*hj) wj = exp(-4.0_dp*r2/(hj*hj)) - wcut
        nd(l, cwk) = mass(j)*wk
        nd(l, cwj) = mmk*wj
        dv1 = vel(1, j) - vel(1, k)
        dv2 = vel(2, j) - vel(2, k)
        dv3 = vel(3, j) - vel(3, k)
        nd(l, cdv) = dv1
        nd(l, cdv + 1) = dv2
        nd(l, cdv + 2) = dv3
        nd(l, cvd) = 0.0_dp + nd(l, cdx)*dv1 + nd(l, cdx + 1)*dv2 + nd(l, cdx + 2)*dv3
        nd(l, cvq) = nd(l, cvd)                ! the viscosity's approach
        if (ngv > 0) nd(l, cvq) = reconstructed_approach(3, nd(l, cvd), nd(l, cdx:cdx + 2), gv(:, k), gv(:, j))
        nd(l, cck) = 0.5_dp*(cs(k) + cs(j))
        nd(l, crk) = 0.5_dp*(rk + rho(j))
        nd(l, cpj) = pres(j)
        nd(l, cvj) = vol(j)
        do e = 1, 3
          do c = 1, 4
            nd(l, cbj + 4*(e - 1) + c - 1) = bop(c, e, j)
          end do
        end do
      end do
      ! 3. the pair terms from the packed data (vectorised): term(:, 1:3) = A_kj (k side),
      ! 4 = G_kj.dv, 5 = A_kj.dv, 6:8 = A_jk (j side).  ivdep: each iteration writes term(l, :)
      ! only (gcc cannot see that nd and term do not overlap and gives up on the alias checks)
      !GCC$ ivdep
      do l = 1, nn
        hj = nd(l, chj)
        r2 = nd(l, cr2)
        dx1 = nd(l, cdx)
        dx2 = nd(l, cdx + 1)
        dx3 = nd(l, cdx + 2)
        dv1 = nd(l, cdv)
        dv2 = nd(l, cdv + 1)
        dv3 = nd(l, cdv + 2)
        vdotr = nd(l, cvq)                       ! the viscosity's approach (= cvd unless reconstructed)
        ck = nd(l, cck)
        rkj = nd(l, crk)
        mk = merge(1.0_dp, 0.0_dp, r2 < hk*hk)
        mj = merge(1.0_dp, 0.0_dp, r2 < hj*hj)
        ! k side: G_kj = (m_j w_k/h_k) B_k phi(dx/h_k)
        u1 = dx1/hk
        u2 = dx2/hk
        u3 = dx3/hk
        wh = nd(l, cwk)/hk
        g1 = wh*(bk(1, 1) + (0.0_dp + bk(2, 1)*u1 + bk(3, 1)*u2 + bk(4, 1)*u3))
        g2 = wh*(bk(1, 2) + (0.0_dp + bk(2, 2)*u1 + bk(3, 2)*u2 + bk(4, 2)*u3))
        g3 = wh*(bk(1, 3) + (0.0_dp + bk(2, 3)*u1 + bk(3, 3)*u2 + bk(4, 3)*u3))
        dd = vdotr/(r2 + sk)
        dd = merge(dd, 0.0_dp, dd < 0.0_dp)
        q = rkj*(-alpha*hk*ck*dd + beta*hk*hk*dd*dd)
        pq = (pk + 0.5_dp*q)*vk
        a1 = pq*g1
        a2 = pq*g2
        a3 = pq*g3
        term(l, 1) = mk*a1
        term(l, 2) = mk*a2
        term(l, 3) = mk*a3
        term(l, 4) = mk*(0.0_dp + g1*dv1 + g2*dv2 + g3*dv3)
        term(l, 5) = mk*(0.0_dp + a1*dv1 + a2*dv2 + a3*dv3)
        ! j side: G_jk = (m_k w_j/h_j) B_j phi(-dx/h_j)
        u1 = -dx1/hj
        u2 = -dx2/hj
        u3 = -dx3/hj
        wh = nd(l, cwj)/hj
        g1 = wh*(nd(l, cbj) + (0.0_dp + nd(l, cbj + 1)*u1 + nd(l, cbj + 2)*u2 + nd(l, cbj + 3)*u3))
        g2 = wh*(nd(l, cbj + 4) + (0.0_dp + nd(l, cbj + 5)*u1 + nd(l, cbj + 6)*u2 + nd(l, cbj + 7)*u3))
        g3 = wh*(nd(l, cbj + 8) + (0.0_dp + nd(l, cbj + 9)*u1 + nd(l, cbj + 10)*u2 + nd(l, cbj + 11)*u3))
        dd = vdotr/(r2 + 0.25_dp*(eps*hj)**2)
        dd = merge(dd, 0.0_dp, dd < 0.0_dp)
        q = rkj*(-alpha*hj*ck*dd + beta*hj*hj*dd*dd)
        pq = (nd(l, cpj) + 0.5_dp*q)*nd(l, cvj)
        term(l, 6) = mj*(pq*g1)
        term(l, 7) = mj*(pq*g2)
        term(l, 8) = mj*(pq*g3)
      end do
      ! 4. the sums, in row order
      f1 = 0.0_dp
      f2 = 0.0_dp
      f3 = 0.0_dp
      heat = 0.0_dp
      div = 0.0_dp
      r2min = huge(1.0_dp)
      kmin = 0
      nneigh(kr) = 0
      do l = 1, nn
        f1 = f1 - term(l, 1)
        f2 = f2 - term(l, 2)
        f3 = f3 - term(l, 3)
        div = div + term(l, 4)
        heat = heat - term(l, 5)
        f1 = f1 + term(l, 6)
        f2 = f2 + term(l, 7)
        f3 = f3 + term(l, 8)
        r2 = nd(l, cr2)
        if (r2 < hk*hk .and. r2 > 0.0_dp) then
          nneigh(kr) = nneigh(kr) + 1
          if (r2 < r2min) then
            r2min = r2
            kmin = jl(l)
          end if
        end if
      end do
      acc(1, kr) = f1/mass(k)
      acc(2, kr) = f2/mass(k)
      acc(3, kr) = f3/mass(k)
      divv(kr) = div
      drho(kr) = -rk*div
      de(kr) = heat/mass(k)
      if (kmin > 0) then
        snn(kr) = sqrt(r2min)
        vrel(kr) = sqrt(sum((vel(:, kmin) - vel(:, k))**2))
      else
        snn(kr) = hk
        vrel(kr) = 0.0_dp
      end if
    end do
  end subroutine cons_hydro_3d1

  !> The approach (v_j - v_k).dx of a pair, dx = x_j - x_k, with both velocities reconstructed
  !> to the pair's midpoint from their fitted gradients, van Leer limited (the limited linear
  !> reconstruction of Frontiere, Raskin & Owen 2017, CRKSPH, and Rosswog 2020, MAGMA2): with
  !> s_k = dx.grad v_k.dx and s_j = dx.grad v_j.dx, (v_j* - v_k*).dx = vdotr - phi (s_k + s_j)/2,
  !> phi = 4 s_k s_j/(s_k + s_j)^2 where the two slopes agree in sign (else 0), i.e.
  !> vdotr - 2 s_k s_j/(s_k + s_j), then clipped to [vdotr, 0] for an approaching pair (vdotr < 0)
  !> and left at vdotr for a receding one: the reconstruction only ever removes viscosity.  It
  !> must not create any on a receding pair (the pair's q would then do work on the expansion
  !> and cool the gas: the 9230-particle Evrard collapse lost its internal energy in the thrown-
  !> out envelope that way) nor add to the paper's.  A linear velocity field (s_k = s_j = vdotr)
  !> leaves no approach, so the viscosity is off in smooth flow (a homologous collapse, a
  !> rarefaction) and on at a jump, where the slopes disagree.  g(d + ndim (e - 1)) =
  !> d v_e/d x_d.  Symmetric in k and j.
  pure real(dp) function reconstructed_approach(ndim, vdotr, dx, gk, gj) result(vq)
    integer, intent(in) :: ndim
    real(dp), intent(in) :: vdotr, dx(ndim), gk(ndim*ndim), gj(ndim*ndim)
    real(dp) :: sk, sj, tk, tj
    integer :: d, e

    sk = 0.0_dp
    sj = 0.0_dp
    do e = 1, ndim
      tk = 0.0_dp
      tj = 0.0_dp
      do d = 1, ndim
        tk = tk + dx(d)*gk(d + ndim*(e - 1))
        tj = tj + dx(d)*gj(d + ndim*(e - 1))
      end do
      sk = sk + tk*dx(e)
      sj = sj + tj*dx(e)
    end do
    vq = vdotr
    if (vdotr < 0.0_dp .and. sk*sj > 0.0_dp) vq = min(0.0_dp, max(vdotr, vdotr - 2.0_dp*sk*sj/(sk + sj)))
  end function reconstructed_approach

  !> Symmetric pair weight of the balance: s_kj = (V_k + V_j)/2 (exp(-4 r^2/H^2) - e^-4)/H for
  !> r < H = max(h_k, h_j) (every pair of the symmetric list), else 0; units of V_k G_kj.
  pure real(dp) function balance_weight(r2, hk, hj, vk, vj) result(sw)
    real(dp), intent(in) :: r2, hk, hj, vk, vj
    real(dp) :: hh

    hh = max(hk, hj)
    sw = 0.0_dp
    if (r2 < hh*hh .and. r2 > 0.0_dp) sw = 0.5_dp*(vk + vj)*(exp(-4.0_dp*r2/(hh*hh)) - exp(-4.0_dp))/hh
  end function balance_weight

  !> The imbalance of the conservative form's pair vectors at the nloc local particles,
  !> res_k = sum_j (V_k G_kj - V_j G_jk) (the force a uniform unit pressure exerts on k, with the
  !> sign of -F), over the symmetric list; bop covers local particles and ghosts.
  subroutine gpm_balance_residual(ndim, ntot, nloc, order, pos, mass, rho, h, wcut, nbo, bop, nnz, offsets, &
                                  indices, res)
    integer, intent(in) :: ndim, ntot, nloc, order, nbo
    integer(i8), intent(in) :: nnz
    real(dp), intent(in) :: pos(ndim, ntot), mass(ntot), rho(ntot), h(ntot), wcut, bop(nbo, ndim, ntot)
    integer(i8), intent(in) :: offsets(nloc + 1)
    integer(i4), intent(in) :: indices(nnz)
    real(dp), intent(out) :: res(ndim, nloc)
    integer :: k, j, d
    integer(i8) :: kk
    real(dp) :: dx(3), g(3), u(1, 3), r2, hk, hj, wk, wj, vk, vj

    do k = 1, nloc
      hk = h(k)
      vk = mass(k)/rho(k)
      res(:, k) = 0.0_dp
      do kk = offsets(k) + 1, offsets(k + 1)
        j = indices(kk) + 1
        if (j == k) cycle
        r2 = 0.0_dp
        do d = 1, ndim
          dx(d) = pos(d, j) - pos(d, k)
          r2 = r2 + dx(d)*dx(d)
        end do
        hj = h(j)
        wk = exp(-4.0_dp*r2/(hk*hk)) - wcut
        if (r2 < hk*hk) then
          u(1, 1:ndim) = dx(1:ndim)/hk
          call pair_operator(ndim, order, nbo, bop(:, :, k), u, mass(j)*wk/hk, g)
          res(:, k) = res(:, k) + vk*g(1:ndim)
        end if
        if (r2 < hj*hj) then
          vj = mass(j)/rho(j)
          u(1, 1:ndim) = -dx(1:ndim)/hj
          wj = wk
          if (hj /= hk) wj = exp(-4.0_dp*r2/(hj*hj)) - wcut
          call pair_operator(ndim, order, nbo, bop(:, :, j), u, mass(k)*wj/hj, g)
          res(:, k) = res(:, k) - vj*g(1:ndim)
        end if
      end do
    end do
  end subroutine gpm_balance_residual

  !> The balance's pair weights s_kj (balance_weight) along the symmetric list, zero for the
  !> self entry and beyond the pair's range, and the Laplacian's diagonal d_k = sum_j s_kj (the
  !> Jacobi preconditioner of the solve): computed once per solve, so that each iteration of
  !> gpm_balance_apply is a plain sparse product.
  subroutine gpm_balance_weights(ndim, ntot, nloc, pos, mass, rho, h, nnz, offsets, indices, s, diag)
    integer, intent(in) :: ndim, ntot, nloc
    integer(i8), intent(in) :: nnz
    real(dp), intent(in) :: pos(ndim, ntot), mass(ntot), rho(ntot), h(ntot)
    integer(i8), intent(in) :: offsets(nloc + 1)
    integer(i4), intent(in) :: indices(nnz)
    real(dp), intent(out) :: s(nnz), diag(nloc)
    integer :: k, j, d
    integer(i8) :: kk
    real(dp) :: r2, vk

    do k = 1, nloc
      vk = mass(k)/rho(k)
      diag(k) = 0.0_dp
      do kk = offsets(k) + 1, offsets(k + 1)
        j = indices(kk) + 1
        s(kk) = 0.0_dp
        if (j == k) cycle
        r2 = 0.0_dp
        do d = 1, ndim
          r2 = r2 + (pos(d, j) - pos(d, k))**2
        end do
        s(kk) = balance_weight(r2, h(k), h(j), vk, mass(j)/rho(j))
        diag(k) = diag(k) + s(kk)
      end do
    end do
  end subroutine gpm_balance_weights

  !> The balance's graph Laplacian: y_k = sum_j s_kj (x_k - x_j) for the nloc local particles,
  !> s the weights of gpm_balance_weights (same list), x covering local particles and ghosts.
  subroutine gpm_balance_apply(ntot, nloc, nc, x, nnz, s, offsets, indices, y)
    integer, intent(in) :: ntot, nloc, nc
    integer(i8), intent(in) :: nnz
    real(dp), intent(in) :: x(nc, ntot), s(nnz)
    integer(i8), intent(in) :: offsets(nloc + 1)
    integer(i4), intent(in) :: indices(nnz)
    real(dp), intent(out) :: y(nc, nloc)
    integer :: k, j
    integer(i8) :: kk

    do k = 1, nloc
      y(:, k) = 0.0_dp
      do kk = offsets(k) + 1, offsets(k + 1)
        j = indices(kk) + 1
        y(:, k) = y(:, k) + s(kk)*(x(:, k) - x(:, j))
      end do
    end do
  end subroutine gpm_balance_apply

  !> The pair vectors of the conservative form's fitted divergence and of its adjoint, for the
  !> discrete projection of the divergence cleaning (gpmtree/physics/cleaning.py), along the
  !> symmetric list of the nloc local particles (bop of local particles and ghosts):
  !>   gkj(:, kk) = G_kj (r_kj < h_k, else 0),  ajk(:, kk) = (V_j/V_k) G_jk (r_kj < h_j, else 0),
  !>   gsum(:, k) = sum_j G_kj,
  !> (zero for the self entry), with G_kj = pair_operator(B_k, (x_j - x_k)/h_k, m_j W_kj/h_k) as in
  !> gpm_hydro_conservative.  Then (gpm_pair_divergence, gpm_pair_adjoint)
  !>   (D u)_k = sum_j G_kj.(u_j - u_k)   (the conservative form's div u, its divb for u = b),
  !>   (D* psi)_k = sum_j (V_j/V_k) G_jk psi_j - psi_k sum_j G_kj,
  !> D* the adjoint of D in the volume-weighted inner product <a, c> = sum_k V_k a_k c_k, so that
  !> D D* is symmetric positive semi-definite in it (conjugate gradients apply).
  subroutine gpm_pair_vectors(ndim, ntot, nloc, order, pos, mass, rho, h, wcut, nbo, bop, nnz, offsets, &
                              indices, gkj, ajk, gsum)
    integer, intent(in) :: ndim, ntot, nloc, order, nbo
    integer(i8), intent(in) :: nnz
    real(dp), intent(in) :: pos(ndim, ntot), mass(ntot), rho(ntot), h(ntot), wcut, bop(nbo, ndim, ntot)
    integer(i8), intent(in) :: offsets(nloc + 1)
    integer(i4), intent(in) :: indices(nnz)
    real(dp), intent(out) :: gkj(ndim, nnz), ajk(ndim, nnz), gsum(ndim, nloc)
    integer :: k, j, d
    integer(i8) :: kk
    real(dp) :: dx(3), g(3), u(1, 3), r2, hk, hj, vk, wk, wj

    do k = 1, nloc
      hk = h(k)
      vk = mass(k)/rho(k)
      gsum(:, k) = 0.0_dp
      do kk = offsets(k) + 1, offsets(k + 1)
        j = indices(kk) + 1
        gkj(:, kk) = 0.0_dp
        ajk(:, kk) = 0.0_dp
        if (j == k) cycle
        r2 = 0.0_dp
        do d = 1, ndim
          dx(d) = pos(d, j) - pos(d, k)
          r2 = r2 + dx(d)*dx(d)
        end do
        hj = h(j)
        if (r2 < hk*hk) then
          wk = exp(-4.0_dp*r2/(hk*hk)) - wcut
          u(1, 1:ndim) = dx(1:ndim)/hk
          call pair_operator(ndim, order, nbo, bop(:, :, k), u, mass(j)*wk/hk, g)
          gkj(:, kk) = g(1:ndim)
          gsum(:, k) = gsum(:, k) + g(1:ndim)
        end if
        if (r2 < hj*hj) then
          wj = exp(-4.0_dp*r2/(hj*hj)) - wcut
          u(1, 1:ndim) = -dx(1:ndim)/hj
          call pair_operator(ndim, order, nbo, bop(:, :, j), u, mass(k)*wj/hj, g)
          ajk(:, kk) = (mass(j)/rho(j))/vk*g(1:ndim)
        end if
      end do
    end do
  end subroutine gpm_pair_vectors

  !> (D u)_k = sum_j G_kj.(u_j - u_k) for the nloc local particles, gkj of gpm_pair_vectors (same
  !> list), u covering local particles and ghosts.
  subroutine gpm_pair_divergence(ndim, ntot, nloc, nnz, gkj, offsets, indices, u, div)
    integer, intent(in) :: ndim, ntot, nloc
    integer(i8), intent(in) :: nnz
    real(dp), intent(in) :: gkj(ndim, nnz), u(ndim, ntot)
    integer(i8), intent(in) :: offsets(nloc + 1)
    integer(i4), intent(in) :: indices(nnz)
    real(dp), intent(out) :: div(nloc)
    integer :: k, j
    integer(i8) :: kk
    real(dp) :: s

    do k = 1, nloc
      s = 0.0_dp
      do kk = offsets(k) + 1, offsets(k + 1)
        j = indices(kk) + 1
        s = s + dot_product(gkj(:, kk), u(:, j) - u(:, k))
      end do
      div(k) = s
    end do
  end subroutine gpm_pair_divergence

  !> (D* psi)_k = sum_j (V_j/V_k) G_jk psi_j - psi_k sum_j G_kj for the nloc local particles
  !> (gpm_pair_vectors' ajk and gsum, same list), psi covering local particles and ghosts.
  subroutine gpm_pair_adjoint(ndim, ntot, nloc, nnz, ajk, gsum, offsets, indices, psi, w)
    integer, intent(in) :: ndim, ntot, nloc
    integer(i8), intent(in) :: nnz
    real(dp), intent(in) :: ajk(ndim, nnz), gsum(ndim, nloc), psi(ntot)
    integer(i8), intent(in) :: offsets(nloc + 1)
    integer(i4), intent(in) :: indices(nnz)
    real(dp), intent(out) :: w(ndim, nloc)
    integer :: k
    integer(i8) :: kk
    real(dp) :: s(3)

    do k = 1, nloc
      s(1:ndim) = 0.0_dp
      do kk = offsets(k) + 1, offsets(k + 1)
        s(1:ndim) = s(1:ndim) + ajk(:, kk)*psi(indices(kk) + 1)
      end do
      w(:, k) = s(1:ndim) - psi(k)*gsum(:, k)
    end do
  end subroutine gpm_pair_adjoint

end module gpm_gpm

!> The GPM fits as they were before issue 13 (one dot product per moment and right-hand side,
!> column-major basis): kept callable only as the reference that benchmarks/bench_fits.py and
!> tests/unit/test_fit_kernels_fast.py compare the fast kernels of module gpm_gpm against.
!> Same arithmetic per particle as gpm_gpm up to the order of the products (see gpm_gpm).
module gpm_gpm_ref
  use gpm_kinds, only: dp, i4, i8
  use gpm_linalg, only: spd_factor, spd_solve
  implicit none
  private
  public :: gpm_fit_fields_ref, gpm_hydro_ref, gpm_operators_ref, gpm_hydro_conservative_ref

contains

  !> Number of monomials of total degree <= order in ndim variables: C(ndim+order, order).
  pure integer function nbasis(ndim, order) result(nb)
    integer, intent(in) :: ndim, order
    select case (ndim)
    case (1)
      nb = order + 1
    case (2)
      nb = (order + 1)*(order + 2)/2
    case default
      nb = (order + 1)*(order + 2)*(order + 3)/6
    end select
  end function nbasis

  !> Longest CSR row (sizes the per-call work arrays).
  pure integer function max_row(nq, offsets) result(m)
    integer, intent(in) :: nq
    integer(i8), intent(in) :: offsets(nq + 1)
    integer :: i
    m = 1
    do i = 1, nq
      m = max(m, int(offsets(i + 1) - offsets(i)))
    end do
  end function max_row

  !> Basis columns phi(1:nn, a) from scaled offsets u(1:nn, d).  Order of the terms: 1; linear
  !> x, y, z; squares x^2, y^2, z^2; cross terms xy, xz, yz; cubes x^3, y^3, z^3; then
  !> x^2 y, x^2 z, y^2 x, y^2 z, z^2 x, z^2 y, xyz (fewer in lower dimension).
  pure subroutine fill_basis(ndim, order, nn, ld, u, phi)
    integer, intent(in) :: ndim, order, nn, ld
    real(dp), intent(in) :: u(ld, ndim)
    real(dp), intent(inout) :: phi(ld, *)
    integer :: a, d, e

    phi(1:nn, 1) = 1.0_dp
    do d = 1, ndim
      phi(1:nn, 1 + d) = u(1:nn, d)
    end do
    if (order < 2) return
    a = ndim + 1
    do d = 1, ndim
      a = a + 1
      phi(1:nn, a) = u(1:nn, d)*u(1:nn, d)
    end do
    do d = 1, ndim
      do e = d + 1, ndim
        a = a + 1
        phi(1:nn, a) = u(1:nn, d)*u(1:nn, e)
      end do
    end do
    if (order < 3) return
    do d = 1, ndim
      a = a + 1
      phi(1:nn, a) = u(1:nn, d)**3
    end do
    do d = 1, ndim
      do e = 1, ndim
        if (e == d) cycle
        a = a + 1
        phi(1:nn, a) = u(1:nn, d)*u(1:nn, d)*u(1:nn, e)
      end do
    end do
    if (ndim == 3) then
      a = a + 1
      phi(1:nn, a) = u(1:nn, 1)*u(1:nn, 2)*u(1:nn, 3)
    end if
  end subroutine fill_basis

  !> Moment matrix of one particle's fit, factored: the basis phi(1:nn, 1:nb), the weighted
  !> basis wphi, and the Cholesky factor m, dsc of the order actually used (order, else 1 when
  !> order fails the condition test; used_order = 0 when even first order fails).
  pure subroutine factor_particle(ndim, order, nn, ld, u, w, rcond_min, phi, wphi, m, dsc, &
                                  used_order, rcond)
    integer, intent(in) :: ndim, order, nn, ld
    real(dp), intent(in) :: u(ld, ndim), w(ld), rcond_min
    real(dp), intent(inout) :: phi(ld, *), wphi(ld, *), m(20, 20), dsc(20)
    integer, intent(out) :: used_order
    real(dp), intent(out) :: rcond
    integer :: nb, a, b, ord
    logical :: ok
    real(dp) :: m0(20, 20)

    nb = nbasis(ndim, order)
    call fill_basis(ndim, order, nn, ld, u, phi)
    do a = 1, nb
      wphi(1:nn, a) = w(1:nn)*phi(1:nn, a)
    end do
    do b = 1, nb
      do a = b, nb
        m0(a, b) = dot_product(wphi(1:nn, a), phi(1:nn, b))
      end do
    end do
    ord = order
    do
      nb = nbasis(ndim, ord)
      m(1:nb, 1:nb) = m0(1:nb, 1:nb)
      call spd_factor(nb, 20, m, dsc, rcond, ok)
      if (ok .and. rcond >= rcond_min) exit
      if (ord == 1) then
        used_order = 0
        return
      end if
      ord = 1
    end do
    used_order = ord
  end subroutine factor_particle

  !> Weighted least-squares fit of nf fields df(1:nn, :) at one particle.  Returns the
  !> coefficients coef(1:nb, :) of the order actually used (coefficients above it are zero),
  !> used_order (0 = failed) and the condition estimate.
  pure subroutine fit_particle(ndim, order, nn, ld, u, w, nf, df, rcond_min, phi, wphi, m, dsc, &
                               coef, used_order, rcond)
    integer, intent(in) :: ndim, order, nn, ld, nf
    real(dp), intent(in) :: u(ld, ndim), w(ld), df(ld, nf), rcond_min
    real(dp), intent(inout) :: phi(ld, *), wphi(ld, *), m(20, 20), dsc(20)
    real(dp), intent(out) :: coef(20, nf)
    integer, intent(out) :: used_order
    real(dp), intent(out) :: rcond
    integer :: nb, a, f

    call factor_particle(ndim, order, nn, ld, u, w, rcond_min, phi, wphi, m, dsc, used_order, rcond)
    coef = 0.0_dp
    if (used_order == 0) return
    nb = nbasis(ndim, used_order)
    do f = 1, nf
      do a = 1, nb
        coef(a, f) = dot_product(wphi(1:nn, a), df(1:nn, f))
      end do
    end do
    call spd_solve(nb, 20, m, dsc, nf, 20, coef)
  end subroutine fit_particle

  !> Gather the neighbours j of particle i inside its own sphere r_ij < h_i, with their weights
  !> w_j = m_j (exp(-4 r_ij^2/h_i^2) - wcut) (see the module header).
  pure subroutine gather(ndim, ntot, i, pos, mass, hi, wcut, k0, k1, indices, ld, nn, jl, u, w, r2l)
    integer, intent(in) :: ndim, ntot, i, ld
    real(dp), intent(in) :: pos(ndim, ntot), mass(ntot), hi, wcut
    integer(i8), intent(in) :: k0, k1
    integer(i4), intent(in) :: indices(*)
    integer, intent(out) :: nn
    integer, intent(out) :: jl(ld)
    real(dp), intent(out) :: u(ld, ndim), w(ld), r2l(ld)
    integer(i8) :: k
    integer :: j, d
    real(dp) :: dx(3), r2, h2, invh

    h2 = hi*hi
    invh = 1.0_dp/hi
    nn = 0
    do k = k0 + 1, k1
      j = indices(k) + 1
      r2 = 0.0_dp
      do d = 1, ndim
        dx(d) = pos(d, j) - pos(d, i)
        r2 = r2 + dx(d)*dx(d)
      end do
      if (r2 >= h2) cycle
      nn = nn + 1
      jl(nn) = j
      r2l(nn) = r2
      do d = 1, ndim
        u(nn, d) = dx(d)*invh
      end do
      w(nn) = mass(j)*(exp(-4.0_dp*r2/h2) - wcut)
    end do
  end subroutine gather

  !> GPM fits of nf fields f(nf, ntot) at the nloc local particles: value (the fitted value at
  !> the particle), gradient and Laplacian (zero at first order).  Used for the first-order GPM
  !> average that smooths initial discontinuities (sec. 5), for tests, and later for b.
  subroutine gpm_fit_fields_ref(ndim, ntot, nloc, order, pos, mass, h, wcut, nf, f, nnz, offsets, indices, &
                            rcond_min, value, grad, lap, nfall, nfail)
    integer, intent(in) :: ndim, ntot, nloc, order, nf
    integer(i8), intent(in) :: nnz
    real(dp), intent(in) :: pos(ndim, ntot), mass(ntot), h(ntot), wcut, f(nf, ntot), rcond_min
    integer(i8), intent(in) :: offsets(nloc + 1)
    integer(i4), intent(in) :: indices(nnz)
    real(dp), intent(out) :: value(nf, nloc), grad(ndim, nf, nloc), lap(nf, nloc)
    integer, intent(out) :: nfall, nfail
    integer :: ld, i, nn, q, d, uo, nb1
    integer, allocatable :: jl(:)
    real(dp), allocatable :: u(:, :), w(:), r2l(:), df(:, :), phi(:, :), wphi(:, :)
    real(dp) :: m(20, 20), dsc(20), coef(20, nf), rc

    ld = max_row(nloc, offsets)
    allocate (jl(ld), u(ld, ndim), w(ld), r2l(ld), df(ld, nf), phi(ld, 20), wphi(ld, 20))
    nfall = 0
    nfail = 0
    nb1 = ndim + 1
    do i = 1, nloc
      call gather(ndim, ntot, i, pos, mass, h(i), wcut, offsets(i), offsets(i + 1), indices, ld, nn, jl, u, w, r2l)
      do q = 1, nf
        df(1:nn, q) = f(q, jl(1:nn)) - f(q, i)
      end do
      call fit_particle(ndim, order, nn, ld, u, w, nf, df, rcond_min, phi, wphi, m, dsc, coef, uo, rc)
      if (uo < order) nfall = nfall + 1
      if (uo == 0) nfail = nfail + 1
      do q = 1, nf
        value(q, i) = f(q, i) + coef(1, q)
        do d = 1, ndim
          grad(d, q, i) = coef(1 + d, q)/h(i)
        end do
        lap(q, i) = 0.0_dp
        if (uo >= 2) lap(q, i) = 2.0_dp*sum(coef(nb1 + 1:nb1 + ndim, q))/(h(i)*h(i))
      end do
    end do
  end subroutine gpm_fit_fields_ref

  !> GPM hydrodynamic right-hand sides for the nloc local particles (see the module header).
  !> pos, vel, mass, rho, pres, cs, h cover local particles and ghosts (ntot); the CSR lists
  !> hold each local particle's neighbours within at least h_i (a list with a skin is fine).
  !> Outputs: acc (dv/dt), drho (drho/dt), de (de/dt, e the specific internal energy), divv;
  !> for the time step: snn (distance to the nearest other particle), vrel (speed relative to
  !> it), nneigh (neighbours within h_i, self excluded); fit statistics nfall, nfail.
  subroutine gpm_hydro_ref(ndim, ntot, nloc, order, pos, vel, mass, rho, pres, cs, h, wcut, nnz, offsets, indices, &
                       alpha, beta, eps, rcond_min, acc, drho, de, divv, snn, vrel, nneigh, nfall, nfail)
    integer, intent(in) :: ndim, ntot, nloc, order
    integer(i8), intent(in) :: nnz
    real(dp), intent(in) :: pos(ndim, ntot), vel(ndim, ntot), mass(ntot), rho(ntot), pres(ntot), cs(ntot), h(ntot)
    real(dp), intent(in) :: wcut
    integer(i8), intent(in) :: offsets(nloc + 1)
    integer(i4), intent(in) :: indices(nnz)
    real(dp), intent(in) :: alpha, beta, eps, rcond_min
    real(dp), intent(out) :: acc(ndim, nloc), drho(nloc), de(nloc), divv(nloc), snn(nloc), vrel(nloc)
    integer(i4), intent(out) :: nneigh(nloc)
    integer, intent(out) :: nfall, nfail
    integer :: ld, i, j, nn, k, d, uo, nf, kmin
    integer, allocatable :: jl(:)
    real(dp), allocatable :: u(:, :), w(:), r2l(:), df(:, :), phi(:, :), wphi(:, :)
    real(dp) :: m(20, 20), dsc(20), coef(20, 3 + 2), rc, hi, dd, vdotr, qij, qbar, r2min, dv2, soft2

    nf = ndim + 2      ! fields: P, q, v_1..v_ndim
    ld = max_row(nloc, offsets)
    allocate (jl(ld), u(ld, ndim), w(ld), r2l(ld), df(ld, nf), phi(ld, 20), wphi(ld, 20))
    nfall = 0
    nfail = 0
    do i = 1, nloc
      hi = h(i)
      call gather(ndim, ntot, i, pos, mass, hi, wcut, offsets(i), offsets(i + 1), indices, ld, nn, jl, u, w, r2l)
      soft2 = 0.25_dp*(eps*hi)**2
      r2min = huge(1.0_dp)
      kmin = 0
      nneigh(i) = 0
      do k = 1, nn
        j = jl(k)
        df(k, 1) = pres(j) - pres(i)
        vdotr = 0.0_dp
        do d = 1, ndim
          df(k, 2 + d) = vel(d, j) - vel(d, i)
          vdotr = vdotr + df(k, 2 + d)*u(k, d)
        end do
        ! (v_i - v_j).(x_i - x_j) = (v_j - v_i).(x_j - x_i) = h_i * sum(dv*u)
        dd = hi*vdotr/(r2l(k) + soft2)
        qij = 0.0_dp
        if (dd < 0.0_dp) qij = 0.5_dp*(rho(i) + rho(j))*(-alpha*hi*0.5_dp*(cs(i) + cs(j))*dd + beta*hi*hi*dd*dd)
        df(k, 2) = qij
        if (j /= i .and. r2l(k) > 0.0_dp) then
          nneigh(i) = nneigh(i) + 1
          if (r2l(k) < r2min) then
            r2min = r2l(k)
            kmin = k
          end if
        end if
      end do
      call fit_particle(ndim, order, nn, ld, u, w, nf, df, rcond_min, phi, wphi, m, dsc, coef, uo, rc)
      if (uo < order) nfall = nfall + 1
      if (uo == 0) nfail = nfail + 1
      qbar = dot_product(w(1:nn), df(1:nn, 2))/sum(w(1:nn))
      divv(i) = 0.0_dp
      do d = 1, ndim
        acc(d, i) = -(coef(1 + d, 1) + coef(1 + d, 2))/(hi*rho(i))
        divv(i) = divv(i) + coef(1 + d, 2 + d)/hi
      end do
      drho(i) = -rho(i)*divv(i)
      de(i) = -(pres(i) + qbar)/rho(i)*divv(i)
      if (kmin > 0) then
        snn(i) = sqrt(r2min)
        dv2 = 0.0_dp
        do d = 1, ndim
          dv2 = dv2 + df(kmin, 2 + d)**2
        end do
        vrel(i) = sqrt(dv2)
      else
        snn(i) = hi
        vrel(i) = 0.0_dp
      end if
    end do
  end subroutine gpm_hydro_ref

  !> Gradient operators of the GPM fits, for the conservative form: the fitted gradient of
  !> particle i is linear in its neighbours' differences,
  !>   grad f_i = sum_j G_ij (f_j - f_i),  G_ij = (w_ij/h_i) B_i phi(u_ij),
  !> with B_i(1:nb, d) = row 1+d of M_i^-1 (M_i the moment matrix, w_ij = m_j W(r_ij, h_i),
  !> u_ij = (x_j - x_i)/h_i).  bop(:, :, i) = B_i for the nloc local particles; columns above the
  !> order a fallback used are zero, and a failed fit gives B_i = 0.
  subroutine gpm_operators_ref(ndim, ntot, nloc, order, pos, mass, h, wcut, nnz, offsets, indices, rcond_min, &
                           nbo, bop, nfall, nfail)
    integer, intent(in) :: ndim, ntot, nloc, order, nbo
    integer(i8), intent(in) :: nnz
    real(dp), intent(in) :: pos(ndim, ntot), mass(ntot), h(ntot), wcut, rcond_min
    integer(i8), intent(in) :: offsets(nloc + 1)
    integer(i4), intent(in) :: indices(nnz)
    real(dp), intent(out) :: bop(nbo, ndim, nloc)
    integer, intent(out) :: nfall, nfail
    integer :: ld, i, nn, d, uo, nb
    integer, allocatable :: jl(:)
    real(dp), allocatable :: u(:, :), w(:), r2l(:), phi(:, :), wphi(:, :)
    real(dp) :: m(20, 20), dsc(20), rhs(20, 3), rc

    ld = max_row(nloc, offsets)
    allocate (jl(ld), u(ld, ndim), w(ld), r2l(ld), phi(ld, 20), wphi(ld, 20))
    nfall = 0
    nfail = 0
    do i = 1, nloc
      call gather(ndim, ntot, i, pos, mass, h(i), wcut, offsets(i), offsets(i + 1), indices, ld, nn, jl, u, w, r2l)
      call factor_particle(ndim, order, nn, ld, u, w, rcond_min, phi, wphi, m, dsc, uo, rc)
      if (uo < order) nfall = nfall + 1
      bop(:, :, i) = 0.0_dp
      if (uo == 0) then
        nfail = nfail + 1
        cycle
      end if
      nb = nbasis(ndim, uo)
      rhs(1:nb, 1:ndim) = 0.0_dp
      do d = 1, ndim
        rhs(1 + d, d) = 1.0_dp
      end do
      call spd_solve(nb, 20, m, dsc, ndim, 20, rhs)
      bop(1:nb, 1:ndim, i) = rhs(1:nb, 1:ndim)
    end do
  end subroutine gpm_operators_ref

  !> G = (w/h) B phi(u) for one pair: the weight w of the neighbour, h and B of the particle
  !> whose fit it is, u the neighbour's scaled offset.
  pure subroutine pair_operator(ndim, order, nbo, bop, u, wh, g)
    integer, intent(in) :: ndim, order, nbo
    real(dp), intent(in) :: bop(nbo, ndim), u(1, ndim), wh
    real(dp), intent(out) :: g(3)
    real(dp) :: phi(1, 20)
    integer :: d

    if (nbo == ndim + 1) then                  ! first order: phi = (1, u)
      do d = 1, ndim
        g(d) = wh*(bop(1, d) + dot_product(bop(2:nbo, d), u(1, 1:ndim)))
      end do
      return
    end if
    call fill_basis(ndim, order, 1, 1, u, phi)
    do d = 1, ndim
      g(d) = wh*dot_product(bop(1:nbo, d), phi(1, 1:nbo))
    end do
  end subroutine pair_operator

  !> GPM hydrodynamics in conservative form for the nloc local particles.  The continuity and
  !> energy equations keep the fitted divergence, div v_k = sum_j G_kj.(v_j - v_k); the
  !> pressure force is its negative adjoint, so that momentum and total energy are conserved
  !> pair by pair (a compatible discretisation; cf. the IAD0 SPH of Garcia-Senz et al. 2012 and
  !> Rosswog 2015, here with the GPM operators G of gpm_operators):
  !>   m_k dv_k/dt = sum_j (A_jk - A_kj),  m_k de_k/dt = -sum_j A_kj.(v_j - v_k),
  !>   A_kj = (P_k + q_kj/2) V_k G_kj,  V_k = m_k/rho_k,  drho_k/dt = -rho_k div v_k,
  !> with q_kj the viscous pressure of eqs. (14)-(16) evaluated with h_k (as in gpm_hydro).  On a
  !> symmetric neighbourhood G_jk = -(V_k/V_j)G_kj and the force is -V_k sum_j (P_k + P_j + q) G_kj,
  !> i.e. each pair's pressure raised by q as in the gradient form.  bop covers local particles
  !> and ghosts (ntot); the CSR list must be the symmetric one (r_kj < max(h_k, h_j) at least).
  subroutine gpm_hydro_conservative_ref(ndim, ntot, nloc, order, pos, vel, mass, rho, pres, cs, h, wcut, nbo, bop, &
                                    nnz, offsets, indices, alpha, beta, eps, acc, drho, de, divv, snn, vrel, &
                                    nneigh)
    integer, intent(in) :: ndim, ntot, nloc, order, nbo
    integer(i8), intent(in) :: nnz
    real(dp), intent(in) :: pos(ndim, ntot), vel(ndim, ntot), mass(ntot), rho(ntot), pres(ntot), cs(ntot), h(ntot)
    real(dp), intent(in) :: wcut
    real(dp), intent(in) :: bop(nbo, ndim, ntot)
    integer(i8), intent(in) :: offsets(nloc + 1)
    integer(i4), intent(in) :: indices(nnz)
    real(dp), intent(in) :: alpha, beta, eps
    real(dp), intent(out) :: acc(ndim, nloc), drho(nloc), de(nloc), divv(nloc), snn(nloc), vrel(nloc)
    integer(i4), intent(out) :: nneigh(nloc)
    integer :: k, j, d, kmin, kr
    integer(i8) :: kk
    real(dp) :: dx(3), dv(3), g(3), f(3), a(3), u(1, 3), r2, hk, hj, vdotr, dd, q, heat, div, r2min, &
                vk, vj, ck, wk, wj

    do k = 1, nloc
      hk = h(k)
      vk = mass(k)/rho(k)
      f = 0.0_dp
      heat = 0.0_dp
      div = 0.0_dp
      r2min = huge(1.0_dp)
      kmin = 0
      nneigh(k) = 0
      do kk = offsets(k) + 1, offsets(k + 1)
        j = indices(kk) + 1
        if (j == k) cycle
        r2 = 0.0_dp
        do d = 1, ndim
          dx(d) = pos(d, j) - pos(d, k)
          r2 = r2 + dx(d)*dx(d)
        end do
        hj = h(j)
        if (r2 >= hk*hk .and. r2 >= hj*hj) cycle  ! a skin entry
        vdotr = 0.0_dp
        do d = 1, ndim
          dv(d) = vel(d, j) - vel(d, k)
          vdotr = vdotr + dx(d)*dv(d)
        end do
        ck = 0.5_dp*(cs(k) + cs(j))
        wk = exp(-4.0_dp*r2/(hk*hk)) - wcut
        if (r2 < hk*hk) then                     ! j in k's fit: A_kj
          u(1, 1:ndim) = dx(1:ndim)/hk
          call pair_operator(ndim, order, nbo, bop(:, :, k), u, mass(j)*wk/hk, g)
          dd = vdotr/(r2 + 0.25_dp*(eps*hk)**2)
          q = 0.0_dp
          if (dd < 0.0_dp) q = 0.5_dp*(rho(k) + rho(j))*(-alpha*hk*ck*dd + beta*hk*hk*dd*dd)
          a(1:ndim) = (pres(k) + 0.5_dp*q)*vk*g(1:ndim)
          f(1:ndim) = f(1:ndim) - a(1:ndim)
          div = div + dot_product(g(1:ndim), dv(1:ndim))
          heat = heat - dot_product(a(1:ndim), dv(1:ndim))
          if (r2 > 0.0_dp) then
            nneigh(k) = nneigh(k) + 1
            if (r2 < r2min) then
              r2min = r2
              kmin = j
            end if
          end if
        end if
        if (r2 < hj*hj) then                     ! k in j's fit: A_jk
          vj = mass(j)/rho(j)
          u(1, 1:ndim) = -dx(1:ndim)/hj
          wj = wk
          if (hj /= hk) wj = exp(-4.0_dp*r2/(hj*hj)) - wcut
          call pair_operator(ndim, order, nbo, bop(:, :, j), u, mass(k)*wj/hj, g)
          dd = vdotr/(r2 + 0.25_dp*(eps*hj)**2)
          q = 0.0_dp
          if (dd < 0.0_dp) q = 0.5_dp*(rho(k) + rho(j))*(-alpha*hj*ck*dd + beta*hj*hj*dd*dd)
          f(1:ndim) = f(1:ndim) + (pres(j) + 0.5_dp*q)*vj*g(1:ndim)
        end if
      end do
      acc(:, k) = f(1:ndim)/mass(k)
      divv(k) = div
      drho(k) = -rho(k)*div
      de(k) = heat/mass(k)
      if (kmin > 0) then
        snn(k) = sqrt(r2min)
        vrel(k) = sqrt(sum((vel(:, kmin) - vel(:, k))**2))
      else
        snn(k) = hk
        vrel(k) = 0.0_dp
      end if
    end do
  end subroutine gpm_hydro_conservative_ref

end module gpm_gpm_ref
