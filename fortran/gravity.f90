!> Self-gravity on the gpmtree octree (Barnes & Hut 1986), direct summation, and the external
!> potentials of the collapse runs (paper sec. 4.5, eq. 19; sec. 5).  3-D only (ndim = 3).
!>
!> Sign and units.  G is an argument; positions, masses and G in any consistent units.  For
!> sources j of weight w_j (mass, or an arbitrary-sign "charge") the potential and field at x are
!>   Phi(x) = -G sum_j w_j g(|x - x_j|),   a(x) = -grad Phi = -G sum_j w_j f(r) (x - x_j),
!> with the Newtonian g = 1/r, f = 1/r**3 beyond the softening.  Self (a target that is itself
!> a source) is excluded by index, from the potential too (GADGET's convention: no self-energy).
!>
!> Softening.  The cubic-spline kernel softening of Hernquist & Katz (1989) in the form of
!> GADGET-2 (Springel 2005, eq. 4): the force is exactly Newtonian for r >= h, with h = 2.8 eps
!> (SPLINE_H_PER_EPS) where eps is the Plummer-equivalent softening (the spline potential at
!> r = 0 is -G m/eps, as a Plummer sphere's).  Per-particle eps_i: a pair uses
!> h_ij = max(h_i, h_j) (symmetric, so the direct sum conserves momentum; the max also lets the
!> walk bound the softening of a whole node by its largest h).  No correction term for
!> variable softening (Price & Monaghan 2007) is included: it needs dh/drho from the hydro,
!> i.e. the driver; it would add a pair term to the particle-particle loop only.
!>
!> Multipoles (gravity_multipoles, one bottom-up pass over the tree of gpm_tree, which is not
!> modified).  For node P with members j, weights w_j, expansion centre c:
!>   M = sum w_j,  A = sum |w_j|,  c = sum |w_j| x_j / A  (the centre of |w|; the box centre if
!>   A = 0),  D = sum w_j s_j,  Q = sum w_j (3 s_j s_j^T - |s_j|**2 I),  s_j = x_j - c,
!>   ext = max_j |s_j|  (exact: a scan of the node's members), size l = largest side of the
!>   node's tight box, hmax = max_j h_j.
!> The centre of |w| is the centre of mass for positive weights (D = 0 up to round-off) and
!> stays inside the node's box and well defined when the net charge M vanishes (issue 12's
!> divergence cleaning), so one routine serves both; the dipole D is carried explicitly.
!> Q is stored as (xx, xy, xz, yy, yz, zz).  Children combine with s = s' + d, d = c_c - c:
!>   D += D_c + M_c d,  Q += Q_c + 3 (D_c d^T + d D_c^T) - 2 (D_c.d) I + M_c (3 d d^T - d^2 I).
!> The expansion at r = x - c, R = |r| (Newtonian, valid for R > ext):
!>   Phi = -G [M/R + D.r/R**3 + r.Q.r/(2 R**5)],
!>   a   =  G [-M r/R**3 + D/R**3 - 3 (D.r) r/R**5 + Q r/R**5 - 5 (r.Q.r) r/(2 R**7)].
!> order = 1 drops Q (monopole + dipole), order = 2 keeps it (quadrupole order).  When no weight
!> is negative (masses) the walk skips the dipole terms (D = 0 up to round-off).
!>
!> Walk (gravity_tree, gravity_points).  Targets go by groups: for tree targets (the particles
!> perm(t) <= nquery) the maximal nodes of <= ngroup particles (or leaves), consecutive ones
!> merged while the group holds <= ngroup particles and its box's largest side stays within
!> GROUP_ELONG x that of its largest part (compact groups open fewer nodes); for an arbitrary
!> target set, runs of ngroup consecutive targets along their Morton curve.  One stack-free walk
!> (node_child / node_next) per group, with the opening test applied to the group's bounding box
!> (d = distance from the node's centre c to the box, 0 inside), builds a shared interaction
!> list: accepted nodes (centre, M, D, Q) and the particles of opened leaves, split into those
!> farther from the group's box than every pair's support (a plain Newtonian list) and the
!> others (spline list).  Then the sums run node by node (particle by particle) with the group's
!> targets in the inner, unit-stride loop, which vectorises without reassociating any sum.
!> A node is opened (never used as a multipole) when any of:
!>   * its tight box overlaps the group's box (a node that contains a target);
!>   * d <= ext + max(h_group, hmax): the expansion would not converge, or a member could be
!>     within softening range of a target -- so accepted nodes are always exactly Newtonian
!>     (Salmon & Warren 1994 / Barnes 1994 safety);
!>   * geometric criterion (crit = 0):  l >= theta d     (Barnes & Hut: accept l/d < theta);
!>   * relative criterion (crit = 1):  G A l**2 >= alpha |a_old| d**4 (GADGET-2, Springel 2005
!>     eq. 18; A = sum |w| so that it works for charges), with |a_old| the smallest of the
!>     group's previous-step |a|.  A group with any |a_old| <= 0 (the first step) uses the
!>     geometric criterion with theta instead.
!> theta = 0 opens every node: the walk is then the direct sum in another order.
!> Interaction counts per target: npn (particle-node), npp (particle-particle, self excluded).
!>
!> External potentials (pure, acceleration and potential at given positions):
!>   smoothed point mass (eq. 19): a = -GM/r**2 (1 - exp(-(r/r0)**3)) r_hat,
!>     Phi(r) = -GM (1 - exp(-X))/r - (GM/r0) Gamma(2/3, X),  X = (r/r0)**3,
!>     (Phi(inf) = 0; Phi(0) = -GM Gamma(2/3)/r0), from Phi = -int_r^inf GM/s**2 (1 - e^{-(s/r0)^3}) ds
!>     with the substitution x = (s/r0)**3 and Gamma(a+1, X) = a Gamma(a, X) + X**a e^{-X};
!>   uniform field: a = g, Phi = -g.x;  harmonic well: a = -omega**2 (x - c),
!>     Phi = omega**2 |x - c|**2 / 2.
!>
!> No module state; all work arrays are local to each call (grown by doubling, never in the
!> inner loops).
module gpm_gravity
  use gpm_kinds, only: dp, i4, i8
  use gpm_tree, only: morton_sort, bounding_cube, tree_rmax
  implicit none
  private
  public :: gravity_multipoles, gravity_tree, gravity_tree_lists, gravity_points, gravity_direct
  public :: spline_pair, upper_gamma, ext_point_mass, ext_uniform, ext_harmonic

  real(dp), parameter, public :: SPLINE_H_PER_EPS = 2.8_dp  !< spline support h / Plummer eps
  integer(i4), parameter, public :: CRIT_GEOMETRIC = 0_i4, CRIT_RELATIVE = 1_i4
  integer(i4), parameter :: NL = 13      !< columns of the node list: c(3), M, D(3), Q(6)
  integer(i4), parameter :: PL = 5       !< columns of the particle list: x(3), w, h
  real(dp), parameter :: GROUP_ELONG = 1.5_dp  !< merged group's side / its largest part's side
  integer(i4), parameter :: SUBGROUP = 8   !< targets per candidate filter of the combined walk's lists

contains

  !> Spline-softened pair kernel of GADGET-2: for separation r2 = |dx|**2 and support h
  !> (h = 2.8 eps; h = 0: Newtonian), fac and wp such that a source of weight 1 gives the
  !> acceleration -fac dx and the potential wp (units of G = 1):
  !>   r >= h: fac = 1/r**3, wp = -1/r;  u = r/h < 1/2: fac = (32/3 - 192/5 u^2 + 32 u^3)/h^3,
  !>   wp = (-14/5 + 16/3 u^2 - 48/5 u^4 + 32/5 u^5)/h;  1/2 <= u < 1: fac = (64/3 - 48 u +
  !>   192/5 u^2 - 32/3 u^3 - 1/(15 u^3))/h^3, wp = (-16/5 + 1/(15 u) + 32/3 u^2 - 16 u^3 +
  !>   48/5 u^4 - 32/15 u^5)/h.
  pure elemental subroutine spline_pair(r2, h, fac, wp)
    real(dp), intent(in) :: r2, h
    real(dp), intent(out) :: fac, wp
    real(dp) :: r, rinv, hinv, u
    if (r2 >= h*h) then
      rinv = 1.0_dp/sqrt(r2)
      fac = rinv*rinv*rinv
      wp = -rinv
    else
      hinv = 1.0_dp/h
      r = sqrt(r2)
      u = r*hinv
      if (u < 0.5_dp) then
        fac = hinv**3*(32.0_dp/3.0_dp + u*u*(32.0_dp*u - 38.4_dp))
        wp = hinv*(-2.8_dp + u*u*(16.0_dp/3.0_dp + u*u*(6.4_dp*u - 9.6_dp)))
      else
        fac = hinv**3*(64.0_dp/3.0_dp - 48.0_dp*u + 38.4_dp*u*u - 32.0_dp/3.0_dp*u*u*u &
                       - 1.0_dp/(15.0_dp*u*u*u))
        wp = hinv*(-3.2_dp + 1.0_dp/(15.0_dp*u) + u*u*(32.0_dp/3.0_dp + u*(-16.0_dp &
                                                                      + u*(9.6_dp - 32.0_dp/15.0_dp*u))))
      end if
    end if
  end subroutine spline_pair

  !> Node multipoles (see the header) of the tree built by gpm_tree: weights w(n) and
  !> Plummer-equivalent softenings eps(n) in storage order; on exit sw, sh (n) are the weights
  !> and spline supports h = 2.8 eps in tree order (the walk's particle data).
  !> ierr = 2: bad arguments (ndim /= 3, nnodes out of range, negative or NaN eps).
  pure subroutine gravity_multipoles(ndim, n, ncap, nnodes, perm, spos, node_first, node_count, &
                                     node_child, node_next, node_bmin, node_bmax, w, eps, sw, sh, &
                                     node_mass, node_absw, node_cen, node_dip, node_quad, &
                                     node_ext, node_hmax, node_size, ierr)
    integer(i4), intent(in) :: ndim, n, ncap, nnodes
    integer(i4), intent(in) :: perm(n)
    real(dp), intent(in) :: spos(n, ndim)
    integer(i4), intent(in) :: node_first(ncap), node_count(ncap), node_child(ncap), node_next(ncap)
    real(dp), intent(in) :: node_bmin(ndim, ncap), node_bmax(ndim, ncap)
    real(dp), intent(in) :: w(n), eps(n)
    real(dp), intent(out) :: sw(n), sh(n)
    real(dp), intent(out) :: node_mass(ncap), node_absw(ncap), node_cen(3, ncap), node_dip(3, ncap)
    real(dp), intent(out) :: node_quad(6, ncap), node_ext(ncap), node_hmax(ncap), node_size(ncap)
    integer(i4), intent(out) :: ierr
    integer(i4) :: p, c, a, b, t
    real(dp) :: m, aw, cen(3), dd(3), s(3), s2, dmc(3), e2, dotd

    ierr = 0
    if (ndim /= 3 .or. nnodes < 1 .or. nnodes > ncap .or. n < 1) then
      ierr = 2
      return
    end if
    do t = 1, n
      sw(t) = w(perm(t))
      sh(t) = SPLINE_H_PER_EPS*eps(perm(t))
    end do
    if (.not. all(sh >= 0.0_dp)) then
      ierr = 2
      return
    end if
    do p = nnodes, 1, -1
      a = node_first(p)
      b = a + node_count(p) - 1
      node_size(p) = maxval(node_bmax(:, p) - node_bmin(:, p))
      if (node_child(p) == 0) then
        m = 0.0_dp
        aw = 0.0_dp
        cen = 0.0_dp
        do t = a, b
          m = m + sw(t)
          aw = aw + abs(sw(t))
          cen = cen + abs(sw(t))*spos(t, :)
        end do
        if (aw > 0.0_dp) then
          cen = cen/aw
        else
          cen = 0.5_dp*(node_bmin(:, p) + node_bmax(:, p))
        end if
        node_mass(p) = m
        node_absw(p) = aw
        node_cen(:, p) = cen
        node_dip(:, p) = 0.0_dp
        node_quad(:, p) = 0.0_dp
        node_hmax(p) = maxval(sh(a:b))
        do t = a, b
          s = spos(t, :) - cen
          s2 = s(1)**2 + s(2)**2 + s(3)**2
          node_dip(:, p) = node_dip(:, p) + sw(t)*s
          node_quad(1, p) = node_quad(1, p) + sw(t)*(3.0_dp*s(1)*s(1) - s2)
          node_quad(2, p) = node_quad(2, p) + sw(t)*(3.0_dp*s(1)*s(2))
          node_quad(3, p) = node_quad(3, p) + sw(t)*(3.0_dp*s(1)*s(3))
          node_quad(4, p) = node_quad(4, p) + sw(t)*(3.0_dp*s(2)*s(2) - s2)
          node_quad(5, p) = node_quad(5, p) + sw(t)*(3.0_dp*s(2)*s(3))
          node_quad(6, p) = node_quad(6, p) + sw(t)*(3.0_dp*s(3)*s(3) - s2)
        end do
      else
        m = 0.0_dp
        aw = 0.0_dp
        cen = 0.0_dp
        node_hmax(p) = 0.0_dp
        c = node_child(p)
        do while (c /= node_next(p))
          m = m + node_mass(c)
          aw = aw + node_absw(c)
          cen = cen + node_absw(c)*node_cen(:, c)
          node_hmax(p) = max(node_hmax(p), node_hmax(c))
          c = node_next(c)
        end do
        if (aw > 0.0_dp) then
          cen = cen/aw
        else
          cen = 0.5_dp*(node_bmin(:, p) + node_bmax(:, p))
        end if
        node_mass(p) = m
        node_absw(p) = aw
        node_cen(:, p) = cen
        node_dip(:, p) = 0.0_dp
        node_quad(:, p) = 0.0_dp
        c = node_child(p)
        do while (c /= node_next(p))
          dd = node_cen(:, c) - cen
          s2 = dd(1)**2 + dd(2)**2 + dd(3)**2
          dmc = node_dip(:, c)
          dotd = dmc(1)*dd(1) + dmc(2)*dd(2) + dmc(3)*dd(3)
          m = node_mass(c)
          node_dip(:, p) = node_dip(:, p) + dmc + m*dd
          node_quad(1, p) = node_quad(1, p) + node_quad(1, c) + 6.0_dp*dmc(1)*dd(1) - 2.0_dp*dotd &
                            + m*(3.0_dp*dd(1)*dd(1) - s2)
          node_quad(2, p) = node_quad(2, p) + node_quad(2, c) + 3.0_dp*(dmc(1)*dd(2) + dd(1)*dmc(2)) &
                            + m*(3.0_dp*dd(1)*dd(2))
          node_quad(3, p) = node_quad(3, p) + node_quad(3, c) + 3.0_dp*(dmc(1)*dd(3) + dd(1)*dmc(3)) &
                            + m*(3.0_dp*dd(1)*dd(3))
          node_quad(4, p) = node_quad(4, p) + node_quad(4, c) + 6.0_dp*dmc(2)*dd(2) - 2.0_dp*dotd &
                            + m*(3.0_dp*dd(2)*dd(2) - s2)
          node_quad(5, p) = node_quad(5, p) + node_quad(5, c) + 3.0_dp*(dmc(2)*dd(3) + dd(2)*dmc(3)) &
                            + m*(3.0_dp*dd(2)*dd(3))
          node_quad(6, p) = node_quad(6, p) + node_quad(6, c) + 6.0_dp*dmc(3)*dd(3) - 2.0_dp*dotd &
                            + m*(3.0_dp*dd(3)*dd(3) - s2)
          c = node_next(c)
        end do
      end if
      e2 = 0.0_dp                                ! exact extent: scan the members
      do t = a, b
        e2 = max(e2, (spos(t, 1) - cen(1))**2 + (spos(t, 2) - cen(2))**2 + (spos(t, 3) - cen(3))**2)
      end do
      node_ext(p) = sqrt(e2)
    end do
  end subroutine gravity_multipoles

  !> Grow a list (cap, ncol) to at least need rows, keeping its first keep rows.
  pure subroutine grow_list(list, need, keep)
    real(dp), allocatable, intent(inout) :: list(:, :)
    integer(i4), intent(in) :: need, keep
    real(dp), allocatable :: tmp(:, :)
    allocate (tmp(max(need, 2*size(list, 1)), size(list, 2)))
    tmp(1:keep, :) = list(1:keep, :)
    call move_alloc(tmp, list)
  end subroutine grow_list

  !> One group: walk the tree against the group's box, build the shared interaction list, then
  !> sum it for each of the group's m targets (tx(m, 3), th(m) spline supports, tself(m) tree
  !> position of the target or 0).  Results acc(m, 3), pot(m), npn(m), npp(m).
  !> slot(n) is work storage (list position of each tree particle appended).
  pure subroutine group_interact(n, ncap, spos, sw, sh, node_first, node_count, node_child, &
                                 node_next, node_bmin, node_bmax, node_mass, node_absw, node_cen, &
                                 node_dip, node_quad, node_ext, node_hmax, node_size, crit, order, &
                                 theta, alpha, gconst, ld, m, tx, th, tself, aold_min, signed, &
                                 nlist, plist, flist, slot, ks, acc, pot, npn, npp, nsr, srt, nrmax, rg, &
                                 cand, ncand, nstack)
    integer(i4), intent(in) :: n, ncap, crit, order, ld, m, nsr
    real(dp), intent(in) :: spos(n, 3), sw(n), sh(n)
    integer(i4), intent(in) :: node_first(ncap), node_count(ncap), node_child(ncap), node_next(ncap)
    real(dp), intent(in) :: node_bmin(3, ncap), node_bmax(3, ncap)
    real(dp), intent(in) :: node_mass(ncap), node_absw(ncap), node_cen(3, ncap), node_dip(3, ncap)
    real(dp), intent(in) :: node_quad(6, ncap), node_ext(ncap), node_hmax(ncap), node_size(ncap)
    real(dp), intent(in) :: theta, alpha, gconst, aold_min
    logical, intent(in) :: signed
    real(dp), intent(in) :: tx(ld, 3), th(ld)
    integer(i4), intent(in) :: tself(ld)
    real(dp), allocatable, intent(inout) :: nlist(:, :), plist(:, :), flist(:, :)
    integer(i4), intent(inout) :: slot(n), ks(ld)
    real(dp), intent(inout) :: acc(ld, 3), pot(ld)
    integer(i4), intent(inout) :: npn(ld), npp(ld)
    real(dp), intent(in) :: srt(nsr), nrmax(*), rg
    integer(i4), allocatable, intent(inout) :: cand(:), nstack(:)
    integer(i4), intent(out) :: ncand
    real(dp) :: gmin(3), gmax(3), hg, d2, g, rs, l, theta2, arel, rr
    integer(i4) :: p, a, b, t, nn, np, nf, i, d, ns, q, qend
    logical :: open, relative

    do d = 1, 3
      gmin(d) = minval(tx(1:m, d))
      gmax(d) = maxval(tx(1:m, d))
    end do
    hg = maxval(th(1:m))
    theta2 = theta*theta
    relative = (crit == CRIT_RELATIVE .and. aold_min > 0.0_dp)
    arel = alpha*aold_min

    ! ---- walk: the interaction list of the group (and, nsr > 0, the neighbour candidates:
    ! the particles within max(rg, srt) of the group's box, from the leaves the walk opens and
    ! from the accepted nodes within that reach, descended after the walk: the gravity list is
    ! the one without neighbours, bit for bit)
    nn = 0
    np = 0
    nf = 0
    ncand = 0
    ns = 0
    p = 1
    do while (p /= 0)
      open = all(node_bmin(:, p) <= gmax) .and. all(node_bmax(:, p) >= gmin)
      if (.not. open) then
        d2 = 0.0_dp
        do d = 1, 3
          g = max(0.0_dp, gmin(d) - node_cen(d, p), node_cen(d, p) - gmax(d))
          d2 = d2 + g*g
        end do
        rs = node_ext(p) + max(hg, node_hmax(p))
        l = node_size(p)
        if (d2 <= rs*rs) then
          open = .true.
        else if (relative) then
          open = gconst*node_absw(p)*l*l >= arel*d2*d2
        else
          open = l*l >= theta2*d2
        end if
      end if
      if (open) then
        if (node_child(p) == 0) then
          a = node_first(p)
          b = a + node_count(p) - 1
          if (np + (b - a + 1) > size(plist, 1)) call grow_list(plist, np + (b - a + 1), np)
          if (nf + (b - a + 1) > size(flist, 1)) call grow_list(flist, nf + (b - a + 1), nf)
          do t = a, b
            d2 = 0.0_dp                           ! particle to group box
            do d = 1, 3
              g = max(0.0_dp, gmin(d) - spos(t, d), spos(t, d) - gmax(d))
              d2 = d2 + g*g
            end do
            if (nsr > 0) then
              if (d2 <= max(rg, srt(t))**2) call push(cand, ncand, t)
            end if
            rs = max(hg, sh(t))
            if (d2 > rs*rs) then                  ! beyond every pair's support: Newtonian
              nf = nf + 1
              flist(nf, 1) = spos(t, 1)
              flist(nf, 2) = spos(t, 2)
              flist(nf, 3) = spos(t, 3)
              flist(nf, 4) = sw(t)
            else
              np = np + 1
              plist(np, 1) = spos(t, 1)
              plist(np, 2) = spos(t, 2)
              plist(np, 3) = spos(t, 3)
              plist(np, 4) = sw(t)
              plist(np, 5) = merge(1.0_dp/max(sh(t), tiny(1.0_dp)), huge(1.0_dp), sh(t) > 0.0_dp)
              slot(t) = np
            end if
          end do
          p = node_next(p)
        else
          p = node_child(p)
        end if
      else
        if (nsr > 0) then                         ! accepted: does it hold candidates?
          if (box_gap2(p) <= max(rg, nrmax(p))**2) call push(nstack, ns, p)
        end if
        nn = nn + 1
        if (nn > size(nlist, 1)) call grow_list(nlist, nn, nn - 1)
        nlist(nn, 1:3) = node_cen(:, p)
        nlist(nn, 4) = node_mass(p)
        nlist(nn, 5:7) = node_dip(:, p)
        if (order >= 2) then
          nlist(nn, 8:13) = node_quad(:, p)
        else
          nlist(nn, 8:13) = 0.0_dp
        end if
        p = node_next(p)
      end if
    end do

    ! ---- the neighbour candidates in the accepted nodes within reach
    do i = 1, ns
      q = nstack(i)
      qend = node_next(q)
      do while (q /= qend)
        rr = max(rg, nrmax(q))
        if (box_gap2(q) > rr*rr) then
          q = node_next(q)
        else if (node_child(q) == 0) then
          do t = node_first(q), node_first(q) + node_count(q) - 1
            d2 = 0.0_dp
            do d = 1, 3
              g = max(0.0_dp, gmin(d) - spos(t, d), spos(t, d) - gmax(d))
              d2 = d2 + g*g
            end do
            if (d2 <= max(rg, srt(t))**2) call push(cand, ncand, t)
          end do
          q = node_next(q)
        else
          q = node_child(q)
        end if
      end do
    end do

    ! ---- sums: node by node and particle by particle, the group's targets in the inner,
    ! unit-stride loops (vectorised over targets; each target's sum keeps the list order)
    acc(1:m, :) = 0.0_dp
    pot(1:m) = 0.0_dp
    do i = 1, m
      ks(i) = 0                                    ! self's list position (0: none)
      if (tself(i) > 0) ks(i) = slot(tself(i))
    end do
    call pn_sum(size(nlist, 1), nlist, nn, ld, m, tx, signed, acc, pot)
    call pp_sum(size(plist, 1), plist, np, ld, m, tx, th, ks, acc, pot)
    call pf_sum(size(flist, 1), flist, nf, ld, m, tx, acc, pot)
    do i = 1, m
      acc(i, 1) = gconst*acc(i, 1)
      acc(i, 2) = gconst*acc(i, 2)
      acc(i, 3) = gconst*acc(i, 3)
      pot(i) = gconst*pot(i)
      npn(i) = nn
      npp(i) = np + nf - merge(1, 0, ks(i) > 0)
    end do

  contains

    !> Squared gap between node q's tight box and the group's box (0 if they overlap).
    pure real(dp) function box_gap2(q) result(s2)
      integer(i4), intent(in) :: q
      integer(i4) :: e
      real(dp) :: gg
      s2 = 0.0_dp
      do e = 1, 3
        gg = max(0.0_dp, gmin(e) - node_bmax(e, q), node_bmin(e, q) - gmax(e))
        s2 = s2 + gg*gg
      end do
    end function box_gap2

  end subroutine group_interact

  !> Append v to the integer list a(1:k), growing it by doubling.
  pure subroutine push(a, k, v)
    integer(i4), allocatable, intent(inout) :: a(:)
    integer(i4), intent(inout) :: k
    integer(i4), intent(in) :: v
    integer(i4), allocatable :: t(:)
    if (k == size(a)) then
      allocate (t(max(64, 2*size(a))))
      t(1:k) = a(1:k)
      call move_alloc(t, a)
    end if
    k = k + 1
    a(k) = v
  end subroutine push

  !> Particle-node sums (G = 1): for each of the nn node rows (c, M, D, Q) and each target i,
  !> acc(i, :) += the expansion's field at tx(i, :), pot(i) += its potential (see the header).
  !> dip = .false.: the dipole terms are skipped (all weights >= 0: D = 0 up to round-off).
  pure subroutine pn_sum(lnl, nlist, nn, ld, m, tx, dip, acc, pot)
    integer(i4), intent(in) :: lnl, nn, ld, m
    real(dp), intent(in) :: nlist(lnl, NL), tx(ld, 3)
    logical, intent(in) :: dip
    real(dp), intent(inout) :: acc(ld, 3), pot(ld)
    real(dp) :: cx, cy, cz, mk, d1, d2, d3, q1, q2, q3, q4, q5, q6
    real(dp) :: dx, dy, dz, r2, rinv, rinv2, r3, r5, r7, qx, qy, qz, rqr, dr, radial
    integer(i4) :: k, i
    do k = 1, nn
      cx = nlist(k, 1)
      cy = nlist(k, 2)
      cz = nlist(k, 3)
      mk = nlist(k, 4)
      d1 = nlist(k, 5)
      d2 = nlist(k, 6)
      d3 = nlist(k, 7)
      q1 = nlist(k, 8)
      q2 = nlist(k, 9)
      q3 = nlist(k, 10)
      q4 = nlist(k, 11)
      q5 = nlist(k, 12)
      q6 = nlist(k, 13)
      if (dip) then
        do i = 1, m
          dx = tx(i, 1) - cx
          dy = tx(i, 2) - cy
          dz = tx(i, 3) - cz
          r2 = dx*dx + dy*dy + dz*dz
          rinv = 1.0_dp/sqrt(r2)
          rinv2 = rinv*rinv
          r3 = rinv*rinv2
          r5 = r3*rinv2
          r7 = r5*rinv2
          qx = q1*dx + q2*dy + q3*dz
          qy = q2*dx + q4*dy + q5*dz
          qz = q3*dx + q5*dy + q6*dz
          rqr = dx*qx + dy*qy + dz*qz
          dr = d1*dx + d2*dy + d3*dz
          radial = -mk*r3 - 3.0_dp*dr*r5 - 2.5_dp*rqr*r7
          acc(i, 1) = acc(i, 1) + (radial*dx + d1*r3 + qx*r5)
          acc(i, 2) = acc(i, 2) + (radial*dy + d2*r3 + qy*r5)
          acc(i, 3) = acc(i, 3) + (radial*dz + d3*r3 + qz*r5)
          pot(i) = pot(i) - (mk*rinv + dr*r3 + 0.5_dp*rqr*r5)
        end do
      else
        do i = 1, m
          dx = tx(i, 1) - cx
          dy = tx(i, 2) - cy
          dz = tx(i, 3) - cz
          r2 = dx*dx + dy*dy + dz*dz
          rinv = 1.0_dp/sqrt(r2)
          rinv2 = rinv*rinv
          r3 = rinv*rinv2
          r5 = r3*rinv2
          qx = q1*dx + q2*dy + q3*dz
          qy = q2*dx + q4*dy + q5*dz
          qz = q3*dx + q5*dy + q6*dz
          rqr = 0.5_dp*(dx*qx + dy*qy + dz*qz)*r5      ! r.Q.r / (2 R**5)
          radial = -(mk*r3 + 5.0_dp*rqr*rinv2)
          acc(i, 1) = acc(i, 1) + (radial*dx + qx*r5)
          acc(i, 2) = acc(i, 2) + (radial*dy + qy*r5)
          acc(i, 3) = acc(i, 3) + (radial*dz + qz*r5)
          pot(i) = pot(i) - (mk*rinv + rqr)
        end do
      end if
    end do
  end subroutine pn_sum

  !> Particle-particle sums (G = 1) over the np list rows (x, y, z, w, 1/h) for each target i
  !> (support th(i); the row ks(i) is the target itself and is skipped): acc(i, :) +=
  !> -w fac dx, pot(i) += w wp, with the spline kernel of spline_pair for the support
  !> max(th(i), h), written branch-free (all three pieces, then a selection) so that the
  !> target loop vectorises: 1/(15 u**3)/h**3 = rinv**3/15, 1/(15 u h) = rinv/15, and
  !> 1/max(h1, h2) = min(1/h1, 1/h2) (h = 0 is stored as 1/h = huge: Newtonian).
  pure subroutine pp_sum(lpl, plist, np, ld, m, tx, th, ks, acc, pot)
    integer(i4), intent(in) :: lpl, np, ld, m
    real(dp), intent(in) :: plist(lpl, PL), tx(ld, 3), th(ld)
    integer(i4), intent(in) :: ks(ld)
    real(dp), intent(inout) :: acc(ld, 3), pot(ld)
    real(dp), parameter :: C1 = 32.0_dp/3.0_dp, C2 = 16.0_dp/3.0_dp, C3 = 64.0_dp/3.0_dp
    real(dp), parameter :: C4 = 32.0_dp/15.0_dp, C15 = 1.0_dp/15.0_dp
    real(dp) :: px, py, pz, wk, hk, dx, dy, dz, r2, r, rinv, hinv, u, u2, h3
    real(dp) :: fn, wn, f1, w1, f2, w2, fac, wp, wf, thinv(m)
    integer(i4) :: k, i
    logical :: self
    do i = 1, m
      thinv(i) = merge(1.0_dp/max(th(i), tiny(1.0_dp)), huge(1.0_dp), th(i) > 0.0_dp)
    end do
    do k = 1, np
      px = plist(k, 1)
      py = plist(k, 2)
      pz = plist(k, 3)
      wk = plist(k, 4)
      hk = plist(k, 5)                             ! 1/h
      do i = 1, m
        dx = tx(i, 1) - px
        dy = tx(i, 2) - py
        dz = tx(i, 3) - pz
        self = (ks(i) == k)
        r2 = merge(1.0_dp, dx*dx + dy*dy + dz*dz, self)
        r = sqrt(r2)
        rinv = 1.0_dp/r
        hinv = min(thinv(i), hk)
        u = r*hinv
        u2 = u*u
        h3 = hinv*hinv*hinv
        fn = rinv*rinv*rinv
        wn = -rinv
        f1 = h3*(C1 + u2*(32.0_dp*u - 38.4_dp))
        w1 = hinv*(-2.8_dp + u2*(C2 + u2*(6.4_dp*u - 9.6_dp)))
        f2 = h3*(C3 - 48.0_dp*u + 38.4_dp*u2 - C1*u2*u) - C15*fn
        w2 = hinv*(-3.2_dp + u2*(C1 + u*(-16.0_dp + u*(9.6_dp - C4*u)))) + C15*rinv
        fac = merge(fn, merge(f1, f2, u < 0.5_dp), u >= 1.0_dp)
        wp = merge(wn, merge(w1, w2, u < 0.5_dp), u >= 1.0_dp)
        wf = merge(0.0_dp, wk, self)
        acc(i, 1) = acc(i, 1) - wf*fac*dx
        acc(i, 2) = acc(i, 2) - wf*fac*dy
        acc(i, 3) = acc(i, 3) - wf*fac*dz
        pot(i) = pot(i) + wf*wp
      end do
    end do
  end subroutine pp_sum

  !> Newtonian particle sums (G = 1) over the nf list rows (x, y, z, w), all of them beyond
  !> every pair's softening support (and never the target itself): acc(i, :) += -w dx/r**3,
  !> pot(i) += -w/r.
  pure subroutine pf_sum(lfl, flist, nf, ld, m, tx, acc, pot)
    integer(i4), intent(in) :: lfl, nf, ld, m
    real(dp), intent(in) :: flist(lfl, 4), tx(ld, 3)
    real(dp), intent(inout) :: acc(ld, 3), pot(ld)
    real(dp) :: px, py, pz, wk, dx, dy, dz, rinv, wr, wf
    integer(i4) :: k, i
    do k = 1, nf
      px = flist(k, 1)
      py = flist(k, 2)
      pz = flist(k, 3)
      wk = flist(k, 4)
      do i = 1, m
        dx = tx(i, 1) - px
        dy = tx(i, 2) - py
        dz = tx(i, 3) - pz
        rinv = 1.0_dp/sqrt(dx*dx + dy*dy + dz*dz)
        wr = wk*rinv
        wf = wr*rinv*rinv
        acc(i, 1) = acc(i, 1) - wf*dx
        acc(i, 2) = acc(i, 2) - wf*dy
        acc(i, 3) = acc(i, 3) - wf*dz
        pot(i) = pot(i) - wr
      end do
    end do
  end subroutine pf_sum

  !> Check the walk's scalar arguments; ierr = 2 if bad.
  pure integer(i4) function check_walk(ndim, ncap, nnodes, crit, order, theta, alpha, ngroup) &
    result(ierr)
    integer(i4), intent(in) :: ndim, ncap, nnodes, crit, order, ngroup
    real(dp), intent(in) :: theta, alpha
    ierr = 0
    if (ndim /= 3 .or. nnodes < 1 .or. nnodes > ncap .or. ngroup < 1 .or. &
        (crit /= CRIT_GEOMETRIC .and. crit /= CRIT_RELATIVE) .or. order < 1 .or. order > 2 .or. &
        .not. (theta >= 0.0_dp) .or. .not. (alpha >= 0.0_dp)) ierr = 2
  end function check_walk

  !> Acceleration acc(3, nquery) and potential pot(nquery) of the tree particles 1..nquery
  !> (storage order; self excluded) from all n tree particles, with the multipoles of
  !> gravity_multipoles (sw, sh and node_* arrays).  aold(nquery): |a| of the previous step
  !> (relative criterion; entries <= 0: that target's group falls back to the geometric test).
  !> npn, npp: particle-node and particle-particle interactions per target.  ierr = 2: bad args.
  subroutine gravity_tree(ndim, n, ncap, nnodes, nquery, perm, spos, sw, sh, node_first, &
                          node_count, node_child, node_next, node_bmin, node_bmax, node_mass, &
                          node_absw, node_cen, node_dip, node_quad, node_ext, node_hmax, &
                          node_size, crit, order, theta, alpha, gconst, ngroup, qmask, aold, acc, &
                          pot, npn, npp, ierr)
    integer(i4), intent(in) :: ndim, n, ncap, nnodes, nquery, crit, order, ngroup
    integer(i4), intent(in) :: perm(n), qmask(nquery)
    real(dp), intent(in) :: spos(n, ndim), sw(n), sh(n)
    integer(i4), intent(in) :: node_first(ncap), node_count(ncap), node_child(ncap), node_next(ncap)
    real(dp), intent(in) :: node_bmin(ndim, ncap), node_bmax(ndim, ncap)
    real(dp), intent(in) :: node_mass(ncap), node_absw(ncap), node_cen(3, ncap), node_dip(3, ncap)
    real(dp), intent(in) :: node_quad(6, ncap), node_ext(ncap), node_hmax(ncap), node_size(ncap)
    real(dp), intent(in) :: theta, alpha, gconst, aold(nquery)
    real(dp), intent(out) :: acc(3, nquery), pot(nquery)
    integer(i4), intent(out) :: npn(nquery), npp(nquery)
    integer(i4), intent(out) :: ierr
    integer(i4) :: noi(1)
    integer(i8) :: nooff(1), nneeded
    real(dp) :: nor(1)

    call walk_tree(ndim, n, ncap, nnodes, nquery, perm, spos, sw, sh, node_first, node_count, node_child, &
                   node_next, node_bmin, node_bmax, node_mass, node_absw, node_cen, node_dip, node_quad, &
                   node_ext, node_hmax, node_size, crit, order, theta, alpha, gconst, ngroup, qmask, aold, &
                   0_i4, nor, 0_i4, noi, noi, 0_i8, nooff, noi, nneeded, acc, pot, npn, npp, ierr)
  end subroutine gravity_tree

  !> gravity_tree (every one of the nquery particles a target) and, from the same walk, the
  !> neighbour lists of those particles (sec. 3.4: "gravitational forces and near-neighbor
  !> lists for GPM are computed simultaneously with a Barnes-Hut tree"): for target i the tree
  !> particles j with r_ij < rad_i (mode 1, gather) or r_ij < max(rad_i, rad_j) (mode 2,
  !> symmetric), self included, as the store indices store(j) (1-based; 0: not in the store)
  !> in CSR form (offsets(nquery + 1), indices(nidx), 0-based), each row ascending in rank(store)
  !> (rank(1:nstore), the driver's global-key order) -- the lists of gpm_tree's
  !> tree_neighbours over the store, entry for entry.  The gravity sums are those of
  !> gravity_tree bit for bit: the walk opens no extra node for the lists; an accepted node that
  !> may hold a neighbour is descended for the lists only.  ierr = 1: nidx too short (nneeded
  !> entries are needed; call again), 3: a neighbour has store index 0 (the halo lacks it).
  subroutine gravity_tree_lists(ndim, n, ncap, nnodes, nquery, perm, spos, sw, sh, node_first, &
                                node_count, node_child, node_next, node_bmin, node_bmax, node_mass, &
                                node_absw, node_cen, node_dip, node_quad, node_ext, node_hmax, &
                                node_size, crit, order, theta, alpha, gconst, ngroup, aold, rad, mode, &
                                nstore, store, rank, nidx, offsets, indices, nneeded, acc, pot, npn, &
                                npp, ierr)
    integer(i4), intent(in) :: ndim, n, ncap, nnodes, nquery, crit, order, ngroup, mode, nstore
    integer(i4), intent(in) :: perm(n), store(n), rank(nstore)
    real(dp), intent(in) :: spos(n, ndim), sw(n), sh(n), rad(n)
    integer(i4), intent(in) :: node_first(ncap), node_count(ncap), node_child(ncap), node_next(ncap)
    real(dp), intent(in) :: node_bmin(ndim, ncap), node_bmax(ndim, ncap)
    real(dp), intent(in) :: node_mass(ncap), node_absw(ncap), node_cen(3, ncap), node_dip(3, ncap)
    real(dp), intent(in) :: node_quad(6, ncap), node_ext(ncap), node_hmax(ncap), node_size(ncap)
    real(dp), intent(in) :: theta, alpha, gconst, aold(nquery)
    integer(i8), intent(in) :: nidx
    integer(i8), intent(out) :: offsets(nquery + 1), nneeded
    integer(i4), intent(out) :: indices(nidx)
    real(dp), intent(out) :: acc(3, nquery), pot(nquery)
    integer(i4), intent(out) :: npn(nquery), npp(nquery)
    integer(i4), intent(out) :: ierr
    integer(i4), allocatable :: qmask(:)

    if (mode /= 1 .and. mode /= 2) then
      ierr = 2
      return
    end if
    allocate (qmask(nquery))
    qmask = 1
    call walk_tree(ndim, n, ncap, nnodes, nquery, perm, spos, sw, sh, node_first, node_count, node_child, &
                   node_next, node_bmin, node_bmax, node_mass, node_absw, node_cen, node_dip, node_quad, &
                   node_ext, node_hmax, node_size, crit, order, theta, alpha, gconst, ngroup, qmask, aold, &
                   n, rad, mode, store, rank, nidx, offsets, indices, nneeded, acc, pot, npn, npp, ierr)
  end subroutine gravity_tree_lists

  !> The walk of gravity_tree and gravity_tree_lists (nsr = n: the lists too, radii rad and
  !> mode; nsr = 0: none, the list arguments unused).
  subroutine walk_tree(ndim, n, ncap, nnodes, nquery, perm, spos, sw, sh, node_first, &
                       node_count, node_child, node_next, node_bmin, node_bmax, node_mass, &
                       node_absw, node_cen, node_dip, node_quad, node_ext, node_hmax, &
                       node_size, crit, order, theta, alpha, gconst, ngroup, qmask, aold, nsr, rad, &
                       mode, store, rank, nidx, offsets, indices, nneeded, acc, pot, npn, npp, ierr)
    integer(i4), intent(in) :: ndim, n, ncap, nnodes, nquery, crit, order, ngroup, nsr, mode
    integer(i4), intent(in) :: perm(n), qmask(nquery), store(*), rank(*)
    real(dp), intent(in) :: spos(n, ndim), sw(n), sh(n), rad(*)
    integer(i4), intent(in) :: node_first(ncap), node_count(ncap), node_child(ncap), node_next(ncap)
    real(dp), intent(in) :: node_bmin(ndim, ncap), node_bmax(ndim, ncap)
    real(dp), intent(in) :: node_mass(ncap), node_absw(ncap), node_cen(3, ncap), node_dip(3, ncap)
    real(dp), intent(in) :: node_quad(6, ncap), node_ext(ncap), node_hmax(ncap), node_size(ncap)
    real(dp), intent(in) :: theta, alpha, gconst, aold(nquery)
    integer(i8), intent(in) :: nidx
    integer(i8), intent(inout) :: offsets(*), nneeded
    integer(i4), intent(inout) :: indices(*)
    real(dp), intent(out) :: acc(3, nquery), pot(nquery)
    integer(i4), intent(out) :: npn(nquery), npp(nquery)
    integer(i4), intent(out) :: ierr
    real(dp), allocatable :: nlist(:, :), plist(:, :), flist(:, :), tx(:, :), th(:), gacc(:, :), gpot(:)
    real(dp), allocatable :: srt(:), nrmax(:)
    integer(i4), allocatable :: slot(:), tself(:), gnpn(:), gnpp(:), ks(:), icand(:), istack(:), tkey(:)
    integer(i4), allocatable :: work(:), tcnt(:), isub(:), cst(:), dst(:)
    integer(i8), allocatable :: tstart(:), ckv(:)
    real(dp), allocatable :: cp(:, :), cr2(:), dp3(:, :), dr2(:)
    integer(i4) :: gp, a, b, t, m, i, ncand
    integer(i8) :: nw, o, k
    real(dp) :: amin, bmin(3), bmax(3), umin(3), umax(3), rg
    logical :: signed

    ierr = check_walk(ndim, ncap, nnodes, crit, order, theta, alpha, ngroup)
    if (ierr /= 0 .or. nquery < 0 .or. nquery > n) then
      ierr = 2
      return
    end if
    if (nsr > 0) offsets(1) = 0
    nneeded = 0
    if (nquery == 0) return
    allocate (nlist(1024, NL), plist(4096, PL), flist(4096, 4), slot(n))
    allocate (icand(256), istack(64), isub(256), ckv(256), cp(3, 256), cr2(256), cst(256))
    allocate (dp3(3, 256), dr2(256), dst(256))
    signed = any(sw < 0.0_dp)                     ! a dipole only where weights change sign
    allocate (tx(ngroup, 3), th(ngroup), tself(ngroup), gacc(ngroup, 3), gpot(ngroup))
    allocate (gnpn(ngroup), gnpp(ngroup), ks(ngroup))
    if (nsr > 0) then                            ! the lists' radii and keys in tree order
      allocate (srt(n), nrmax(nnodes), tkey(n), tcnt(nquery), tstart(nquery), work(1024))
      do t = 1, n
        srt(t) = rad(perm(t))
        tkey(t) = 0
        if (store(perm(t)) > 0) tkey(t) = rank(store(perm(t)))
      end do
      if (.not. all(srt >= 0.0_dp)) then
        ierr = 2
        return
      end if
      call tree_rmax(n, ncap, nnodes, srt, node_first, node_count, node_child, node_next, nrmax)
      nw = 0
    else
      allocate (srt(0), nrmax(1), tkey(0), tcnt(0), tstart(0), work(0))
    end if
    ! groups: consecutive maximal nodes of <= ngroup particles (or leaves), merged along the
    ! curve while the group stays within ngroup targets (an oversized leaf goes in chunks)
    m = 0
    amin = huge(1.0_dp)
    rg = 0.0_dp
    gp = 1
    do while (gp /= 0)
      if (node_count(gp) > ngroup .and. node_child(gp) /= 0) then
        gp = node_child(gp)
        cycle
      end if
      a = node_first(gp)
      b = a + node_count(gp) - 1
      if (m > 0) then                            ! merge only while the group stays compact
        umin = min(bmin, node_bmin(:, gp))
        umax = max(bmax, node_bmax(:, gp))
        if (m + (b - a + 1) > ngroup .or. maxval(umax - umin) > GROUP_ELONG* &
            max(maxval(bmax - bmin), maxval(node_bmax(:, gp) - node_bmin(:, gp)))) then
          call flush_group()
        end if
      end if
      if (m == 0) then
        bmin = node_bmin(:, gp)
        bmax = node_bmax(:, gp)
      else
        bmin = min(bmin, node_bmin(:, gp))
        bmax = max(bmax, node_bmax(:, gp))
      end if
      do t = a, b
        i = perm(t)
        if (i > nquery) cycle
        if (qmask(i) == 0) cycle                 ! not a target now (inactive time bin)
        if (m == ngroup) call flush_group()
        m = m + 1
        tx(m, :) = spos(t, :)
        th(m) = sh(t)
        tself(m) = t
        amin = min(amin, aold(i))
        if (nsr > 0) rg = max(rg, srt(t))
      end do
      gp = node_next(gp)
    end do
    if (m > 0) call flush_group()
    if (ierr /= 0 .or. nsr == 0) return
    nneeded = nw
    if (nw > nidx) then
      ierr = 1
      return
    end if
    do i = 1, nquery
      offsets(i + 1) = offsets(i) + tcnt(i)
    end do
    do i = 1, nquery
      o = offsets(i)
      do k = 1, tcnt(i)
        indices(o + k) = work(tstart(i) + k)
      end do
    end do

  contains

    !> Interact the buffered group of m targets, scatter the results (and the lists), empty it.
    subroutine flush_group()
      integer(i4) :: q, j, c, tq, q0, q1, nsub
      real(dp) :: r2, rq2, smin(3), smax(3), rs, g2, x1, x2, x3
      if (.not. (amin > 0.0_dp)) amin = 0.0_dp
      call group_interact(n, ncap, spos, sw, sh, node_first, node_count, node_child, node_next, &
                          node_bmin, node_bmax, node_mass, node_absw, node_cen, node_dip, &
                          node_quad, node_ext, node_hmax, node_size, crit, order, theta, alpha, &
                          gconst, ngroup, m, tx, th, tself, amin, signed, nlist, plist, flist, &
                          slot, ks, gacc, gpot, gnpn, gnpp, nsr, srt, nrmax, rg, icand, ncand, istack)
      do q = 1, m
        j = perm(tself(q))
        acc(:, j) = gacc(q, :)
        pot(j) = gpot(q)
        npn(j) = gnpn(q)
        npp(j) = gnpp(q)
      end do
      if (nsr > 0) then                          ! each target's row, ascending in the key
        if (size(isub) < ncand) then
          deallocate (isub, ckv, cp, cr2, cst, dp3, dr2, dst)
          allocate (isub(2*ncand), ckv(2*ncand), cp(3, 2*ncand), cr2(2*ncand), cst(2*ncand))
          allocate (dp3(3, 2*ncand), dr2(2*ncand), dst(2*ncand))
        end if
        ! the candidates sorted by key (packed key * 2^31 + slot: one contiguous int64 sort),
        ! then packed: positions, squared radii, store indices (-1: not in the store)
        do i = 1, ncand
          ckv(i) = int(tkey(icand(i)), i8)*2147483648_i8 + int(i, i8)
        end do
        call sort_i8(ncand, ckv)
        do i = 1, ncand
          c = icand(int(iand(ckv(i), 2147483647_i8), i4))
          cp(:, i) = spos(c, :)
          cr2(i) = merge(srt(c)**2, 0.0_dp, mode == 2)
          cst(i) = store(perm(c)) - 1
        end do
        ! sub-groups of SUBGROUP consecutive targets (tree order: compact), each with the
        ! candidates within its reach (the sorted order kept), then each target's exact test
        do q0 = 1, m, SUBGROUP
          q1 = min(m, q0 + SUBGROUP - 1)
          smin = huge(1.0_dp)
          smax = -huge(1.0_dp)
          rs = 0.0_dp
          do q = q0, q1
            smin = min(smin, spos(tself(q), :))
            smax = max(smax, spos(tself(q), :))
            rs = max(rs, srt(tself(q)))
          end do
          nsub = 0
          do i = 1, ncand
            g2 = max(0.0_dp, smin(1) - cp(1, i), cp(1, i) - smax(1))**2 + &
                 max(0.0_dp, smin(2) - cp(2, i), cp(2, i) - smax(2))**2 + &
                 max(0.0_dp, smin(3) - cp(3, i), cp(3, i) - smax(3))**2
            if (g2 < max(rs*rs, cr2(i))) then
              nsub = nsub + 1
              dp3(:, nsub) = cp(:, i)
              dr2(nsub) = cr2(i)
              dst(nsub) = cst(i)
            end if
          end do
          do q = q0, q1
            tq = tself(q)
            j = perm(tq)
            tstart(j) = nw
            rq2 = srt(tq)**2
            x1 = spos(tq, 1)
            x2 = spos(tq, 2)
            x3 = spos(tq, 3)
            if (nw + nsub > size(work, kind=i8)) call grow_int(work, nw, nw + nsub)
            do i = 1, nsub
              r2 = (dp3(1, i) - x1)**2 + (dp3(2, i) - x2)**2 + (dp3(3, i) - x3)**2
              if (r2 < max(rq2, dr2(i))) then
                if (dst(i) < 0) ierr = 3
                nw = nw + 1
                work(nw) = dst(i)
              end if
            end do
            tcnt(j) = int(nw - tstart(j), i4)
          end do
        end do
        rg = 0.0_dp
      end if
      m = 0
      amin = huge(1.0_dp)
    end subroutine flush_group

  end subroutine walk_tree

  !> Grow the integer buffer a to at least need entries (doubling), keeping a(1:k).
  pure subroutine grow_int(a, k, need)
    integer(i4), allocatable, intent(inout) :: a(:)
    integer(i8), intent(in) :: k, need
    integer(i4), allocatable :: t(:)
    allocate (t(max(need, 2*size(a, kind=i8))))
    t(1:k) = a(1:k)
    call move_alloc(t, a)
  end subroutine grow_int

  !> Sort a(1:k) ascending (heapsort).
  pure subroutine sort_i8(k, a)
    integer(i4), intent(in) :: k
    integer(i8), intent(inout) :: a(:)
    integer(i4) :: i, e
    integer(i8) :: tmp
    do i = k/2, 1, -1
      call sift_i8(a, i, k)
    end do
    do e = k, 2, -1
      tmp = a(1)
      a(1) = a(e)
      a(e) = tmp
      call sift_i8(a, 1_i4, e - 1)
    end do
  end subroutine sort_i8

  !> The heap's sift-down of a(r0) within a(1:last).
  pure subroutine sift_i8(a, r0, last)
    integer(i8), intent(inout) :: a(:)
    integer(i4), intent(in) :: r0, last
    integer(i4) :: r, c
    integer(i8) :: t
    r = r0
    do
      c = 2*r
      if (c > last) exit
      if (c < last) then
        if (a(c + 1) > a(c)) c = c + 1
      end if
      if (a(c) <= a(r)) exit
      t = a(r)
      a(r) = a(c)
      a(c) = t
      r = c
    end do
  end subroutine sift_i8

  !> Acceleration and potential at nt arbitrary points tpos(3, nt) with Plummer softenings
  !> teps(nt) (pair: max of the spline supports), from all tree particles (none excluded).
  !> Groups: runs of ngroup consecutive targets along their Morton curve.  As gravity_tree.
  subroutine gravity_points(ndim, n, ncap, nnodes, spos, sw, sh, node_first, node_count, &
                            node_child, node_next, node_bmin, node_bmax, node_mass, node_absw, &
                            node_cen, node_dip, node_quad, node_ext, node_hmax, node_size, crit, &
                            order, theta, alpha, gconst, ngroup, nt, tpos, teps, aold, acc, pot, &
                            npn, npp, ierr)
    integer(i4), intent(in) :: ndim, n, ncap, nnodes, crit, order, ngroup, nt
    real(dp), intent(in) :: spos(n, ndim), sw(n), sh(n)
    integer(i4), intent(in) :: node_first(ncap), node_count(ncap), node_child(ncap), node_next(ncap)
    real(dp), intent(in) :: node_bmin(ndim, ncap), node_bmax(ndim, ncap)
    real(dp), intent(in) :: node_mass(ncap), node_absw(ncap), node_cen(3, ncap), node_dip(3, ncap)
    real(dp), intent(in) :: node_quad(6, ncap), node_ext(ncap), node_hmax(ncap), node_size(ncap)
    real(dp), intent(in) :: theta, alpha, gconst, tpos(3, nt), teps(nt), aold(nt)
    real(dp), intent(out) :: acc(3, nt), pot(nt)
    integer(i4), intent(out) :: npn(nt), npp(nt)
    integer(i4), intent(out) :: ierr
    real(dp), allocatable :: nlist(:, :), plist(:, :), flist(:, :), tx(:, :), th(:), gacc(:, :), gpot(:)
    integer(i4), allocatable :: slot(:), tself(:), gnpn(:), gnpp(:), ks(:), order_t(:), icand(:), istack(:)
    integer(i8), allocatable :: keys(:)
    integer(i4) :: k, m, t, i, ncand
    real(dp) :: lo(3), width, amin, nosr(1)
    logical :: signed

    ierr = check_walk(ndim, ncap, nnodes, crit, order, theta, alpha, ngroup)
    if (ierr /= 0 .or. nt < 0) then
      ierr = 2
      return
    end if
    if (nt == 0) return
    if (.not. all(teps >= 0.0_dp)) then
      ierr = 2
      return
    end if
    allocate (keys(nt), order_t(nt))
    call bounding_cube(3, nt, tpos, lo, width)
    call morton_sort(3, nt, tpos, lo, width, keys, order_t)
    allocate (nlist(1024, NL), plist(4096, PL), flist(4096, 4), slot(n))
    signed = any(sw < 0.0_dp)                     ! a dipole only where weights change sign
    allocate (tx(ngroup, 3), th(ngroup), tself(ngroup), gacc(ngroup, 3), gpot(ngroup))
    allocate (gnpn(ngroup), gnpp(ngroup), ks(ngroup), icand(1), istack(1))
    nosr = 0.0_dp
    tself = 0
    k = 1
    do while (k <= nt)
      m = min(ngroup, nt - k + 1)
      amin = huge(1.0_dp)
      do t = 1, m
        i = order_t(k + t - 1)
        tx(t, :) = tpos(:, i)
        th(t) = SPLINE_H_PER_EPS*teps(i)
        amin = min(amin, aold(i))
      end do
      if (.not. (amin > 0.0_dp)) amin = 0.0_dp
      call group_interact(n, ncap, spos, sw, sh, node_first, node_count, node_child, node_next, &
                          node_bmin, node_bmax, node_mass, node_absw, node_cen, node_dip, &
                          node_quad, node_ext, node_hmax, node_size, crit, order, theta, alpha, &
                          gconst, ngroup, m, tx, th, tself, amin, signed, nlist, plist, flist, &
                          slot, ks, &
                          gacc, gpot, gnpn, gnpp, 0_i4, nosr, nosr, 0.0_dp, icand, ncand, istack)
      do t = 1, m
        i = order_t(k + t - 1)
        acc(:, i) = gacc(t, :)
        pot(i) = gpot(t)
        npn(i) = gnpn(t)
        npp(i) = gnpp(t)
      end do
      k = k + m
    end do
  end subroutine gravity_points

  !> Direct summation, O(n nt): acceleration and potential at targets tpos(3, nt) (softenings
  !> teps) from sources pos(3, n) with weights w and softenings eps (Plummer-equivalent; pair
  !> support max(2.8 eps_i, 2.8 eps_j)); tself(t) = the source index of target t (excluded),
  !> 0 for none.  ierr = 2: bad arguments.
  pure subroutine gravity_direct(n, pos, w, eps, nt, tpos, teps, tself, gconst, acc, pot, ierr)
    integer(i4), intent(in) :: n, nt
    real(dp), intent(in) :: pos(3, n), w(n), eps(n), tpos(3, nt), teps(nt), gconst
    integer(i4), intent(in) :: tself(nt)
    real(dp), intent(out) :: acc(3, nt), pot(nt)
    integer(i4), intent(out) :: ierr
    real(dp) :: ax, ay, az, ph, dx, dy, dz, r2, fac, wp, ht
    integer(i4) :: i, j
    ierr = 0
    if (n < 0 .or. nt < 0) then
      ierr = 2
      return
    end if
    if (.not. (all(eps >= 0.0_dp) .and. all(teps >= 0.0_dp))) then
      ierr = 2
      return
    end if
    do i = 1, nt
      ht = SPLINE_H_PER_EPS*teps(i)
      ax = 0.0_dp
      ay = 0.0_dp
      az = 0.0_dp
      ph = 0.0_dp
      do j = 1, n
        if (j == tself(i)) cycle
        dx = tpos(1, i) - pos(1, j)
        dy = tpos(2, i) - pos(2, j)
        dz = tpos(3, i) - pos(3, j)
        r2 = dx*dx + dy*dy + dz*dz
        call spline_pair(r2, max(ht, SPLINE_H_PER_EPS*eps(j)), fac, wp)
        ax = ax - w(j)*fac*dx
        ay = ay - w(j)*fac*dy
        az = az - w(j)*fac*dz
        ph = ph + w(j)*wp
      end do
      acc(1, i) = gconst*ax
      acc(2, i) = gconst*ay
      acc(3, i) = gconst*az
      pot(i) = gconst*ph
    end do
  end subroutine gravity_direct

  !> Upper incomplete gamma function Gamma(a, x) = int_x^inf t**(a-1) e^-t dt (not
  !> regularised), a > 0, x >= 0: the series of gamma(a, x) for x < a + 1, else the continued
  !> fraction (modified Lentz), both to ~1e-16 relative (Numerical Recipes 6.2).
  pure elemental real(dp) function upper_gamma(a, x) result(g)
    real(dp), intent(in) :: a, x
    real(dp), parameter :: EPSR = 1.0e-16_dp, FPMIN = 1.0e-300_dp
    real(dp) :: ap, del, s, b, c, d, h, an
    integer(i4) :: k
    if (x <= 0.0_dp) then
      g = gamma(a)
    else if (x < a + 1.0_dp) then
      ap = a
      del = 1.0_dp/a
      s = del
      do k = 1, 500
        ap = ap + 1.0_dp
        del = del*x/ap
        s = s + del
        if (abs(del) < abs(s)*EPSR) exit
      end do
      g = gamma(a) - s*exp(-x + a*log(x))
    else
      b = x + 1.0_dp - a
      c = 1.0_dp/FPMIN
      d = 1.0_dp/b
      h = d
      do k = 1, 500
        an = -k*(k - a)
        b = b + 2.0_dp
        d = an*d + b
        if (abs(d) < FPMIN) d = FPMIN
        c = b + an/c
        if (abs(c) < FPMIN) c = FPMIN
        d = 1.0_dp/d
        del = d*c
        h = h*del
        if (abs(del - 1.0_dp) < EPSR) exit
      end do
      g = exp(-x + a*log(x))*h
    end if
  end function upper_gamma

  !> Smoothed point mass of the paper's eq. 19 at centre c: a = -GM/r**2 (1 - exp(-(r/r0)**3))
  !> r_hat, Phi = -GM (1 - exp(-X))/r - (GM/r0) Gamma(2/3, X), X = (r/r0)**3 (Phi(inf) = 0).
  !> gm = G M; r0 > 0.  Finite at r = 0 (a = 0, Phi = -GM Gamma(2/3)/r0).
  pure subroutine ext_point_mass(n, pos, c, gm, r0, acc, pot)
    integer(i4), intent(in) :: n
    real(dp), intent(in) :: pos(3, n), c(3), gm, r0
    real(dp), intent(out) :: acc(3, n), pot(n)
    real(dp), parameter :: TWO3 = 2.0_dp/3.0_dp
    real(dp) :: s(3), r2, r, x, f3, f1
    integer(i4) :: i
    do i = 1, n
      s = pos(:, i) - c
      r2 = s(1)**2 + s(2)**2 + s(3)**2
      r = sqrt(r2)
      x = (r/r0)**3
      ! f3 = (1 - e^-X)/r**3, f1 = (1 - e^-X)/r, by their series at small X (no expm1 in Fortran)
      if (x < 1.0e-3_dp) then
        f3 = (1.0_dp - x*(0.5_dp - x*(1.0_dp/6.0_dp - x/24.0_dp)))/r0**3
        f1 = f3*r2
      else
        f1 = (1.0_dp - exp(-x))/r
        f3 = f1/r2
      end if
      acc(:, i) = -gm*f3*s
      pot(i) = -gm*f1 - gm/r0*upper_gamma(TWO3, x)
    end do
  end subroutine ext_point_mass

  !> Uniform field g(3): a = g, Phi = -g.x.
  pure subroutine ext_uniform(n, pos, g, acc, pot)
    integer(i4), intent(in) :: n
    real(dp), intent(in) :: pos(3, n), g(3)
    real(dp), intent(out) :: acc(3, n), pot(n)
    integer(i4) :: i
    do i = 1, n
      acc(:, i) = g
      pot(i) = -(g(1)*pos(1, i) + g(2)*pos(2, i) + g(3)*pos(3, i))
    end do
  end subroutine ext_uniform

  !> Harmonic well of angular frequency omega about c: a = -omega**2 (x - c),
  !> Phi = omega**2 |x - c|**2 / 2.
  pure subroutine ext_harmonic(n, pos, c, omega, acc, pot)
    integer(i4), intent(in) :: n
    real(dp), intent(in) :: pos(3, n), c(3), omega
    real(dp), intent(out) :: acc(3, n), pot(n)
    real(dp) :: s(3), w2
    integer(i4) :: i
    w2 = omega*omega
    do i = 1, n
      s = pos(:, i) - c
      acc(:, i) = -w2*s
      pot(i) = 0.5_dp*w2*(s(1)**2 + s(2)**2 + s(3)**2)
    end do
  end subroutine ext_harmonic

end module gpm_gravity
