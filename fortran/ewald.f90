!> The periodic Green's function of the Laplacian in a rectangular box by Ewald summation, for
!> the Poisson divergence cleaning of issue 12 (paper sec. 3.3; gpmtree/cleaning.py).
!>
!> For a box of sides L = (Lx, Ly, Lz), volume V, the periodic Green's function with a uniform
!> neutralising background (the k = 0 mode removed; "tin-foil" boundary conditions) is
!>   G_p(r) = sum_n erfc(a |r + n L|)/|r + n L| + (4 pi / V) sum_{k /= 0} exp(-k^2/(4 a^2))/k^2
!>            cos(k.r) - pi/(a^2 V),
!> k = 2 pi (i/Lx, j/Ly, l/Lz), independent of the splitting parameter a (Ewald 1921; e.g.
!> Hernquist, Bouchet & Suto 1991 eqs. 2.9-2.10).  It solves lap G_p = -4 pi (delta - 1/V) and
!> tends to 1/|r| at r -> 0.  Its gradient is the sum of the term-by-term gradients.
!>
!> Image subtraction (nsub(d) >= 0): the routine returns K = G_p - sum_{|n_d| <= nsub(d)} 1/|r + n L|
!> instead (the images given to the tree walk are removed; their real-space terms become
!> -erf(a s)/s, finite at s = 0 with the limit -2 a/sqrt(pi) and zero gradient), which is
!> smooth inside |r_d| <= (nsub(d) + 1) L_d.  nsub = -1 (any component): the full G_p.
!>
!> Truncation: real-space images |n_d| <= nr(d), reciprocal modes |m_d| <= nk(d); the caller
!> (gpmtree/cleaning.py ewald_parameters) chooses a, nr, nk for a stated accuracy.
!> No module state.
module gpm_ewald
  use gpm_kinds, only: dp, i4
  implicit none
  private
  public :: ewald_green

  real(dp), parameter :: PI = 3.14159265358979323846264338327950288_dp

contains

  !> G_p (or K, see the header) and its gradient at m separations r(3, m): phi(m), grad(3, m).
  !> box(3) the sides, a the splitting parameter, nr(3), nk(3) the truncation, nsub the
  !> subtracted images per axis (-1: none).  ierr = 2: bad arguments.
  pure subroutine ewald_green(m, r, box, a, nr, nk, nsub, phi, grad, ierr)
    integer(i4), intent(in) :: m, nr(3), nk(3), nsub(3)
    real(dp), intent(in) :: r(3, m), box(3), a
    real(dp), intent(out) :: phi(m), grad(3, m)
    integer(i4), intent(out) :: ierr
    real(dp) :: vol, s(3), s2, sr, f, g(3), kv(3), k2, c, ph, sa, e2, tsp
    real(dp), allocatable :: kvec(:, :), kcoef(:)
    integer(i4) :: i, ix, iy, iz, nkt, q
    logical :: sub

    ierr = 0
    if (m < 0 .or. .not. (a > 0.0_dp) .or. any(nr < 0) .or. any(nk < 0) .or. &
        .not. all(box > 0.0_dp) .or. any(nsub > nr)) then
      ierr = 2
      return
    end if
    vol = box(1)*box(2)*box(3)
    tsp = 2.0_dp/sqrt(PI)
    ! the reciprocal-space modes (half of them: cos is even, sin odd, so k and -k pair up)
    nkt = 0
    allocate (kvec(3, (2*nk(1) + 1)*(2*nk(2) + 1)*(2*nk(3) + 1)), kcoef((2*nk(1) + 1)*(2*nk(2) + 1)*(2*nk(3) + 1)))
    do iz = -nk(3), nk(3)
      do iy = -nk(2), nk(2)
        do ix = -nk(1), nk(1)
          if (ix < 0 .or. (ix == 0 .and. (iy < 0 .or. (iy == 0 .and. iz <= 0)))) cycle
          kv = 2.0_dp*PI*[real(ix, dp)/box(1), real(iy, dp)/box(2), real(iz, dp)/box(3)]
          k2 = kv(1)**2 + kv(2)**2 + kv(3)**2
          nkt = nkt + 1
          kvec(:, nkt) = kv
          kcoef(nkt) = 2.0_dp*(4.0_dp*PI/vol)*exp(-k2/(4.0_dp*a*a))/k2   ! 2: the -k partner
        end do
      end do
    end do
    do i = 1, m
      ph = -PI/(a*a*vol)
      g = 0.0_dp
      do iz = -nr(3), nr(3)
        do iy = -nr(2), nr(2)
          do ix = -nr(1), nr(1)
            s = r(:, i) + [ix*box(1), iy*box(2), iz*box(3)]
            s2 = s(1)**2 + s(2)**2 + s(3)**2
            sub = abs(ix) <= nsub(1) .and. abs(iy) <= nsub(2) .and. abs(iz) <= nsub(3) .and. all(nsub >= 0)
            sa = a*sqrt(s2)
            if (sub) then                         ! -erf(a s)/s, regular at s = 0
              if (sa < 1.0e-6_dp) then
                ph = ph - tsp*a*(1.0_dp - sa*sa/3.0_dp)
                g = g + tsp*a**3*(2.0_dp/3.0_dp)*s  ! d/ds(-erf(as)/s) ~ (2/3)(2/sqrt(pi)) a^3 s
              else
                sr = sqrt(s2)
                e2 = exp(-sa*sa)
                ph = ph - erf(sa)/sr
                f = (erf(sa)/sr - tsp*a*e2)/s2   ! -(1/s) d/ds(-erf(as)/s) ... as a factor of s
                g = g + f*s
              end if
            else
              if (sa > 6.0_dp) cycle              ! erfc(6) = 2e-17
              sr = sqrt(s2)
              e2 = exp(-sa*sa)
              ph = ph + erfc(sa)/sr
              f = -(erfc(sa)/sr + tsp*a*e2)/s2
              g = g + f*s
            end if
          end do
        end do
      end do
      do q = 1, nkt
        c = kvec(1, q)*r(1, i) + kvec(2, q)*r(2, i) + kvec(3, q)*r(3, i)
        ph = ph + kcoef(q)*cos(c)
        g = g - kcoef(q)*sin(c)*kvec(:, q)
      end do
      phi(i) = ph
      grad(:, i) = g
    end do
  end subroutine ewald_green

end module gpm_ewald
