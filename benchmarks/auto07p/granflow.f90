!---------------------------------------------------------------------------------------------
! AUTO-07p model of the steady chute flow of Anderson & Jackson (J. Fluid Mech. 1992):
! the paper's Appendix (A1)-(A6) in the depth coordinate Y = y/h in [0, 1], with the closures
! of Lun et al. (1984) (granflow_fem/closures.py), the frictional normal stress (14) and EXACT
! Coulomb friction: where the frictional yield stress N_f sin(phi) reaches the shear stress
! B N the layer does not shear (the max(0, .) form of A2), and the wall slips only where
! B N > N_f tan(delta) (the same form of A5).  No regularization.
!
! Stresses are scaled by rho_p g d cos(theta), T* = T/(g d cos(theta)), u* = u/sqrt(g h sin),
! gamma = du~/dy~ with u~ = u/sqrt(g d cos(theta)) = sqrt(A B) u*.
!
! States (functions of Y), chosen so that every Newton iterate is physical:
!   U(1) = z = logit(nu/nu0)        (0 < nu < nu0)
!   U(2) = s = ln T*                (T* > 0)
!   U(3) = Q = f3 sqrt(T*) dT*/dY   (conductive flux, Y units)
!   U(4) = u*
!   U(5) = M = int_0^Y nu u* dY     (mass flux)
! The normal stress is N = f1(nu) T* + N_f(nu) (A1, its integrated form dN/dY = -A nu solved
! for dz/dY), the shear stress B N (A2 integrated; S(1) = B W), and
!   gamma = max(0, B N - sin(phi) N_f) / (f2 sqrt(T*))                     (A2, locking)
!   dQ/dY = A^2 [f5 T*^(3/2) - f2 sqrt(T*) gamma^2]                        (A3)
!   du*/dY = sqrt(A/B) gamma
! Boundary conditions:
!   Y = 0:  sqrt(A B) D c_w sqrt(T*) u* = max(0, B N - tan(delta) N_f)     (A5, eq. 17)
!           Q = f3 sqrt(T*) [A C f6 T* - A^2 B D f7 u*^2]                  (A6, eq. 18)
!           M = 0
!   Y = 1:  N = W(nu_s) = (pi/6) (nu_s/nu0)^k                              (free-surface load)
!           Q = 0                                                          (A4)
!           PAR(2) = A^(3/2) sqrt(sin theta) M(1)                          (mdot*, a free PAR)
! c_w = pi sqrt(3)/(6 nu0) nu g0 (eq. 19).
!
! With IJAC /= 0 FUNC and BCND also return their exact state Jacobians DFDU and DBC (the
! derivatives of what they compute, max(0, .) included, piecewise), for AUTO's JAC = -1: AUTO
! then differences only the parameters.  Its extended systems (the fold curves of ISW = 2)
! difference the Jacobian once more, which finite-difference Jacobians (JAC = 0) cannot bear.
!
! Parameters:  PAR(1) = A = h/d, PAR(2) = mdot* (defined by the last boundary condition, so it
! can be the principal continuation parameter: its folds are the extrema of mdot*);
! PVLS outputs PAR(3) = u_sl*, PAR(4) = u_L*, PAR(5) = T0*, PAR(6) = hold-up, PAR(7) = nu_s.
! Physical parameters (set by the driver, never here): PAR(21) theta [deg], 22 e, 23 e_w,
! 24 phi [deg], 25 delta [deg], 26 specularity phi', 27 nu0, 28 nu_min, 29 Fr*, 30 p, 31 n,
! 32 p_f, 33 k (surface-load exponent).
!---------------------------------------------------------------------------------------------

MODULE granular
  IMPLICIT NONE
  DOUBLE PRECISION, PARAMETER :: PI = 3.14159265358979323846D0
  DOUBLE PRECISION, PARAMETER :: DEG = PI/180.0D0
  ! bounds on |z|, |s| and A below which every physical state lies by far: a wild Newton
  ! iterate (after a step over a fold) then gives a large finite residual, AUTO rejects it and
  ! halves the step, instead of a NaN that its convergence test would let through
  DOUBLE PRECISION, PARAMETER :: ZMAX = 30.0D0, SMAX = 60.0D0, AMIN = 1.0D-3

  ! the closures at one volume fraction, with the derivatives the normal balance needs
  TYPE closure
    DOUBLE PRECISION :: nu, dnudz, g0, f1, df1, f2, f3, f5, nf, dnf, cw
  END TYPE closure

  ! the z-derivatives of a closure's members for the exact Jacobians: dnu = dnu/dz (0 where
  ! |z| is clamped at ZMAX), d2nu = d(dnudz)/dz, and the d/dnu of df1, dnf, f2, f3, f5, c_w
  TYPE slopes
    DOUBLE PRECISION :: dnu, d2nu, ddf1, ddnf, df2, df3, df5, dcw
  END TYPE slopes

CONTAINS

  TYPE(closure) FUNCTION closures_at(z, par) RESULT(c)
    ! closures.py: g0, f1, f2, f3, f5, N_f (eq. 14 scaled as A21) and c_w (eq. 19) at
    ! nu = nu0/(1 + exp(-z)); nu0 - nu and 1 - (nu/nu0)^(1/3) are formed without cancellation
    DOUBLE PRECISION, INTENT(IN) :: z, par(*)
    DOUBLE PRECISION :: nu0, numin, ez, r, omr, om, cr, gap, dg0, x, cost, fr, p, n, e
    nu0 = par(27); numin = par(28); p = par(30); n = par(31)
    e = par(22); cost = COS(par(21)*DEG)
    ez = EXP(-MIN(ABS(z), ZMAX))
    IF (z >= 0) THEN
      r = 1.0D0/(1.0D0 + ez); omr = ez/(1.0D0 + ez)          ! r = nu/nu0, omr = 1 - r
    ELSE
      r = ez/(1.0D0 + ez); omr = 1.0D0/(1.0D0 + ez)
    END IF
    c%nu = nu0*r
    om = nu0*omr
    c%dnudz = nu0*r*omr
    cr = r**(1.0D0/3.0D0)
    gap = omr/(1.0D0 + cr + cr*cr)                            ! 1 - (nu/nu0)^(1/3)
    c%g0 = 1.0D0/gap
    dg0 = c%g0**2/(3.0D0*nu0*cr*cr)                           ! d g0/d nu
    c%f1 = c%nu*(1.0D0 + 4.0D0*c%nu*c%g0)
    c%df1 = 1.0D0 + 8.0D0*c%nu*c%g0 + 4.0D0*c%nu**2*dg0
    c%f2 = 5.0D0*SQRT(PI)/72.0D0*((1.0D0 + 1.6D0*c%nu*c%g0)**2/c%g0 &
           + 768.0D0/(25.0D0*PI)*c%nu**2*c%g0)
    c%f3 = 25.0D0*SQRT(PI)/128.0D0*((1.0D0 + 2.4D0*c%nu*c%g0)**2/c%g0 &
           + 512.0D0/(25.0D0*PI)*c%nu**2*c%g0)
    c%f5 = 12.0D0/SQRT(PI)*(1.0D0 - e*e)*c%nu**2*c%g0
    fr = par(32)*par(29)/cost
    x = c%nu - numin
    IF (x > 0) THEN
      c%nf = fr*x**p/om**n
      c%dnf = fr*(p*x**(p - 1.0D0)/om**n + n*x**p/om**(n + 1.0D0))
    ELSE
      c%nf = 0.0D0; c%dnf = 0.0D0
    END IF
    c%cw = PI*SQRT(3.0D0)/(6.0D0*nu0)*c%nu*c%g0
  END FUNCTION closures_at

  TYPE(slopes) FUNCTION slopes_at(z, par, c) RESULT(d)
    ! the derivatives of closures_at(z, par) = c: with g0' = dg0/dnu = g0^2/(3 nu0 (nu/nu0)^(2/3))
    ! and g0'' = 2 g0'^2/g0 - 2 g0'/(3 nu), each closure's d/dnu, times dnu/dz in the Jacobians
    DOUBLE PRECISION, INTENT(IN) :: z, par(*)
    TYPE(closure), INTENT(IN) :: c
    DOUBLE PRECISION :: nu0, numin, p, n, e, r, g1, g2, a, da, x, om, fr
    nu0 = par(27); numin = par(28); p = par(30); n = par(31); e = par(22)
    r = c%nu/nu0
    IF (ABS(z) < ZMAX) THEN
      d%dnu = c%dnudz; d%d2nu = c%dnudz*(1.0D0 - 2.0D0*r)
    ELSE
      d%dnu = 0.0D0; d%d2nu = 0.0D0
    END IF
    g1 = c%g0**2/(3.0D0*nu0*(r**(1.0D0/3.0D0))**2)
    g2 = 2.0D0*g1**2/c%g0 - 2.0D0*g1/(3.0D0*c%nu)
    d%ddf1 = 8.0D0*c%g0 + 16.0D0*c%nu*g1 + 4.0D0*c%nu**2*g2
    a = 1.0D0 + 1.6D0*c%nu*c%g0; da = 1.6D0*(c%g0 + c%nu*g1)
    d%df2 = 5.0D0*SQRT(PI)/72.0D0*(2.0D0*a*da/c%g0 - a*a*g1/c%g0**2 &
            + 768.0D0/(25.0D0*PI)*(2.0D0*c%nu*c%g0 + c%nu**2*g1))
    a = 1.0D0 + 2.4D0*c%nu*c%g0; da = 2.4D0*(c%g0 + c%nu*g1)
    d%df3 = 25.0D0*SQRT(PI)/128.0D0*(2.0D0*a*da/c%g0 - a*a*g1/c%g0**2 &
            + 512.0D0/(25.0D0*PI)*(2.0D0*c%nu*c%g0 + c%nu**2*g1))
    d%df5 = 12.0D0/SQRT(PI)*(1.0D0 - e*e)*(2.0D0*c%nu*c%g0 + c%nu**2*g1)
    x = c%nu - numin
    IF (x > 0) THEN
      om = nu0 - c%nu; fr = par(32)*par(29)/COS(par(21)*DEG)
      d%ddnf = fr*(p*(p - 1.0D0)*x**(p - 2.0D0)/om**n + 2.0D0*p*n*x**(p - 1.0D0)/om**(n + 1.0D0) &
               + n*(n + 1.0D0)*x**p/om**(n + 2.0D0))
    ELSE
      d%ddnf = 0.0D0
    END IF
    d%dcw = PI*SQRT(3.0D0)/(6.0D0*nu0)*(c%g0 + c%nu*g1)
  END FUNCTION slopes_at

  DOUBLE PRECISION FUNCTION temperature(s)
    ! T* = exp(s), s within +-SMAX
    DOUBLE PRECISION, INTENT(IN) :: s
    temperature = EXP(MAX(-SMAX, MIN(s, SMAX)))
  END FUNCTION temperature

  DOUBLE PRECISION FUNCTION dtemperature(s)
    ! dT*/ds of temperature(s): T*, and 0 where s is clamped
    DOUBLE PRECISION, INTENT(IN) :: s
    dtemperature = MERGE(EXP(s), 0.0D0, ABS(s) < SMAX)
  END FUNCTION dtemperature

  DOUBLE PRECISION FUNCTION surface_load(nu, par)
    ! W = (pi/6) (nu_s/nu0)^k
    DOUBLE PRECISION, INTENT(IN) :: nu, par(*)
    surface_load = PI/6.0D0*(nu/par(27))**par(33)
  END FUNCTION surface_load

END MODULE granular

SUBROUTINE FUNC(NDIM, U, ICP, PAR, IJAC, F, DFDU, DFDP)
  ! (A1)-(A3) as first-order ODEs in Y, with the max(0, .) locking form of A2
  USE granular
  IMPLICIT NONE
  INTEGER, INTENT(IN) :: NDIM, ICP(*), IJAC
  DOUBLE PRECISION, INTENT(IN) :: U(NDIM), PAR(*)
  DOUBLE PRECISION, INTENT(OUT) :: F(NDIM)
  DOUBLE PRECISION, INTENT(INOUT) :: DFDU(NDIM,NDIM), DFDP(NDIM,*)
  TYPE(closure) :: c
  TYPE(slopes) :: d
  DOUBLE PRECISION :: A, B, T, sqT, N, dsdY, excess, den, G, dT, N_z, E_z, E_s, G_z, G_s, &
                      num_z, den_z
  A = MAX(PAR(1), AMIN); B = TAN(PAR(21)*DEG)
  c = closures_at(U(1), PAR)
  T = temperature(U(2)); sqT = SQRT(T)
  N = c%f1*T + c%nf
  dsdY = U(3)/(c%f3*sqT*T)
  excess = MAX(0.0D0, B*N - SIN(PAR(24)*DEG)*c%nf)          ! f2 sqrt(T*) gamma
  F(1) = (-A*c%nu - c%f1*T*dsdY)/((c%df1*T + c%dnf)*c%dnudz) ! dN/dY = -A nu
  F(2) = dsdY
  F(3) = A*A*(c%f5*T*sqT - excess**2/(c%f2*sqT))             ! (A3)
  F(4) = SQRT(A/B)*excess/(c%f2*sqT)                         ! du*/dY = sqrt(A/B) gamma
  F(5) = c%nu*U(4)
  IF (IJAC == 0) RETURN
  ! the state Jacobian dF/dU, term by term; T*_s = dT*/ds, the other subscripts likewise
  d = slopes_at(U(1), PAR, c)
  dT = dtemperature(U(2))
  den = (c%df1*T + c%dnf)*c%dnudz
  G = excess/(c%f2*sqT)                                      ! gamma
  N_z = (c%df1*T + c%dnf)*d%dnu
  IF (excess > 0) THEN
    E_z = B*N_z - SIN(PAR(24)*DEG)*c%dnf*d%dnu; E_s = B*c%f1*dT
  ELSE
    E_z = 0.0D0; E_s = 0.0D0
  END IF
  G_z = E_z/(c%f2*sqT) - G*d%df2*d%dnu/c%f2
  G_s = E_s/(c%f2*sqT) - 0.5D0*G*dT/T
  num_z = -A*d%dnu - U(3)/sqT*(c%df1*c%f3 - c%f1*d%df3)/c%f3**2*d%dnu
  den_z = (d%ddf1*T + d%ddnf)*d%dnu*c%dnudz + (c%df1*T + c%dnf)*d%d2nu
  DFDU(1:NDIM, 1:NDIM) = 0.0D0
  DFDU(1,1) = (num_z - F(1)*den_z)/den
  DFDU(1,2) = (0.5D0*c%f1*U(3)/(c%f3*sqT*T) - F(1)*c%df1*c%dnudz)*dT/den
  DFDU(1,3) = -c%f1/(c%f3*sqT)/den
  DFDU(2,1) = -dsdY*d%df3*d%dnu/c%f3
  DFDU(2,2) = -1.5D0*dsdY*dT/T
  DFDU(2,3) = 1.0D0/(c%f3*sqT*T)
  DFDU(3,1) = A*A*(d%df5*d%dnu*T*sqT - E_z*G - excess*G_z)
  DFDU(3,2) = A*A*(1.5D0*c%f5*sqT*dT - E_s*G - excess*G_s)
  DFDU(4,1) = SQRT(A/B)*G_z
  DFDU(4,2) = SQRT(A/B)*G_s
  DFDU(5,1) = d%dnu*U(4)
  DFDU(5,4) = c%nu
END SUBROUTINE FUNC

SUBROUTINE BCND(NDIM, PAR, ICP, NBC, U0, U1, FB, IJAC, DBC)
  ! wall laws (A5)-(A6) at Y = 0, free surface at Y = 1, and the definition of mdot*
  USE granular
  IMPLICIT NONE
  INTEGER, INTENT(IN) :: NDIM, ICP(*), NBC, IJAC
  DOUBLE PRECISION, INTENT(IN) :: PAR(*), U0(NDIM), U1(NDIM)
  DOUBLE PRECISION, INTENT(OUT) :: FB(NBC)
  DOUBLE PRECISION, INTENT(INOUT) :: DBC(NBC,*)
  TYPE(closure) :: c0, c1
  TYPE(slopes) :: d0, d1
  DOUBLE PRECISION :: A, B, C, D, T0, sqT0, N0, T1, N1, P, E, dT0, N_z, E_z, E_s, H
  A = MAX(PAR(1), AMIN); B = TAN(PAR(21)*DEG); C = 1.0D0 - PAR(23)**2; D = PAR(26)
  c0 = closures_at(U0(1), PAR)
  T0 = temperature(U0(2)); sqT0 = SQRT(T0)
  N0 = c0%f1*T0 + c0%nf
  FB(1) = (SQRT(A*B)*D*c0%cw*sqT0*U0(4) &
           - MAX(0.0D0, B*N0 - TAN(PAR(25)*DEG)*c0%nf))/N0   ! (A5): f6 = 1.5 c_w/f3, f7 = c_w/f3
  FB(2) = U0(3) - sqT0*(A*C*1.5D0*c0%cw*T0 - A*A*B*D*c0%cw*U0(4)**2)   ! (A6)
  FB(3) = U0(5)
  c1 = closures_at(U1(1), PAR)
  T1 = temperature(U1(2))
  N1 = c1%f1*T1 + c1%nf
  FB(4) = LOG(N1) - LOG(surface_load(c1%nu, PAR))
  FB(5) = U1(3)
  FB(6) = PAR(2) - A**1.5D0*SQRT(SIN(PAR(21)*DEG))*U1(5)
  IF (IJAC == 0) RETURN
  ! the state Jacobian: DBC(:, 1:NDIM) = dFB/dU0, DBC(:, NDIM+1:2 NDIM) = dFB/dU1
  DBC(1:NBC, 1:2*NDIM) = 0.0D0
  d0 = slopes_at(U0(1), PAR, c0)
  dT0 = dtemperature(U0(2))
  P = SQRT(A*B)*D*c0%cw*sqT0*U0(4)
  E = B*N0 - TAN(PAR(25)*DEG)*c0%nf
  N_z = (c0%df1*T0 + c0%dnf)*d0%dnu
  IF (E > 0) THEN
    E_z = B*N_z - TAN(PAR(25)*DEG)*c0%dnf*d0%dnu; E_s = B*c0%f1*dT0
  ELSE
    E_z = 0.0D0; E_s = 0.0D0
  END IF
  DBC(1,1) = (P*d0%dcw*d0%dnu/c0%cw - E_z - FB(1)*N_z)/N0
  DBC(1,2) = (0.5D0*P*dT0/T0 - E_s - FB(1)*c0%f1*dT0)/N0
  DBC(1,4) = SQRT(A*B)*D*c0%cw*sqT0/N0
  H = A*C*1.5D0*T0*sqT0 - A*A*B*D*sqT0*U0(4)**2              ! FB(2) = Q - c_w H
  DBC(2,1) = -d0%dcw*d0%dnu*H
  DBC(2,2) = -c0%cw*(2.25D0*A*C*sqT0 - 0.5D0*A*A*B*D*U0(4)**2/sqT0)*dT0
  DBC(2,3) = 1.0D0
  DBC(2,4) = 2.0D0*c0%cw*A*A*B*D*sqT0*U0(4)
  DBC(3,5) = 1.0D0
  d1 = slopes_at(U1(1), PAR, c1)
  DBC(4,NDIM+1) = ((c1%df1*T1 + c1%dnf)/N1 - PAR(33)/c1%nu)*d1%dnu
  DBC(4,NDIM+2) = c1%f1*dtemperature(U1(2))/N1
  DBC(5,NDIM+3) = 1.0D0
  DBC(6,NDIM+5) = -A**1.5D0*SQRT(SIN(PAR(21)*DEG))
END SUBROUTINE BCND

SUBROUTINE STPNT(NDIM, U, PAR, T)
  ! a uniform thin layer at h/d = 1 as the first guess (nu/nu0 = 0.4, T* = 0.3, u* = 1.2);
  ! AUTO corrects it onto the branch in its first step
  IMPLICIT NONE
  INTEGER, INTENT(IN) :: NDIM
  DOUBLE PRECISION, INTENT(INOUT) :: U(NDIM), PAR(*)
  DOUBLE PRECISION, INTENT(IN) :: T
  DOUBLE PRECISION, PARAMETER :: r = 0.4D0, temp = 0.3D0, u_star = 1.2D0
  PAR(1) = 1.0D0
  PAR(2) = 0.3D0
  U(1) = LOG(r/(1.0D0 - r))
  U(2) = LOG(temp)
  U(3) = 0.0D0
  U(4) = u_star
  U(5) = 0.26D0*u_star*T
END SUBROUTINE STPNT

SUBROUTINE PVLS(NDIM, U, PAR)
  ! solution measures: u_sl*, u_L*, T0*, hold-up H = N(0) - N(1), nu_s
  USE granular
  IMPLICIT NONE
  INTEGER, INTENT(IN) :: NDIM
  DOUBLE PRECISION, INTENT(IN) :: U(NDIM)
  DOUBLE PRECISION, INTENT(INOUT) :: PAR(*)
  DOUBLE PRECISION, EXTERNAL :: GETP
  TYPE(closure) :: c0, c1
  DOUBLE PRECISION :: s0, s1
  s0 = GETP('BV0', 2, U); s1 = GETP('BV1', 2, U)
  c0 = closures_at(GETP('BV0', 1, U), PAR)
  c1 = closures_at(GETP('BV1', 1, U), PAR)
  PAR(3) = GETP('BV0', 4, U)
  PAR(4) = GETP('BV1', 4, U)
  PAR(5) = EXP(s0)
  PAR(6) = (c0%f1*EXP(s0) + c0%nf) - (c1%f1*EXP(s1) + c1%nf)
  PAR(7) = c1%nu
END SUBROUTINE PVLS

SUBROUTINE ICND
END SUBROUTINE ICND

SUBROUTINE FOPT
END SUBROUTINE FOPT
