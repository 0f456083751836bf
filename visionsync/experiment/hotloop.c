/* The compiled twin of the encoder/ideal control loop of visionsync.experiment.runner.simulate.
 *
 * One call runs control ticks [k0, k1) of a run whose sensors are joint sensors (ideal or encoder)
 * without latency on the control ticks, whose estimators are pass-throughs and whose link is
 * ideal or has a fixed delay (two arms): sensors -> estimator -> controller.measure -> link ->
 * controller.torque -> ctrl -> record -> mj_step, as the Python loop does, operation for operation (the same order of floating-point
 * operations, libm's sin/cos, nearbyint for Python's round-half-even; built with
 * -ffp-contract=off and without -ffast-math), so that its arrays are the Python loop's bit for bit.
 * The desired trajectories, the controller law (surfaces, regressor, adaptation, robust term,
 * coupling) and the encoder are ported from visionsync/trajectories.py, visionsync/control/ and
 * visionsync/sensors/joint.py; visionsync/experiment/compiled.py packs the parameters (the layout
 * constants below are mirrored there) and syncs the state back into the Python objects.
 *
 * mj_step is the wheel's own: libmujoco is dlopen'ed by path (RTLD_NOLOAD first: the mujoco Python
 * module has loaded it already) and the model and data are the Python objects' own (their
 * `_address`).
 */
#define PY_SSIZE_T_CLEAN
#include <Python.h>
#include <dlfcn.h>
#include <math.h>
#include <stdint.h>
#include <string.h>

#include <mujoco/mujoco.h>

typedef void (*mj_step_fn)(const mjModel *, mjData *);
typedef int (*mj_version_fn)(void);

static mj_step_fn step_fn = NULL;

/* ---- layout of the parameter and state arrays (mirrored in compiled.py) ---- */
enum { G_NARMS, G_NTICKS, G_CSTEPS, G_RECEVERY, G_NQ, G_NV, G_EXTRAP, G_WIDTH, G_LINK, G_QCAP, G_NI };
enum { GF_DT, GF_TLIMIT, GF_DELAY, GF_NF };
enum { Q_ARRIVAL, Q_MSG, Q_SENDER = 6, Q_STRIDE = 8 }; /* a message in flight on a delayed link */
enum { L_STRIDE = 5 };                                 /* a delivered message's log row */
enum {
  AI_I1, AI_I2, AI_J1, AI_J2, AI_A1, AI_A2, AI_SENSOR, AI_PERIOD, AI_PHASE, AI_SURFACE, AI_ROTATE,
  AI_NP, AI_ADAPT, AI_GAMMA, AI_LOWER, AI_UPPER, AI_ROBUST, AI_CPL, AI_KEPS, AI_TRAJ, AI_HEAD0,
  AI_WINDUP, AI_STRIDE = 24
};
enum {
  AF_RES = 0, AF_ALPHA = 1, AF_T = 2, AF_L1 = 3, AF_L2 = 4, AF_MARGIN = 5, AF_LAM = 6, AF_KD = 10,
  AF_BETA = 14, AF_KEPS = 18, AF_ROT = 22, AF_GRAV = 24, AF_GDIAG = 26, AF_GFULL = 31,
  AF_LOWER = 56, AF_UPPER = 61, AF_DZ2 = 66, AF_RK = 67, AF_RPHI = 69, AF_TRAJ = 71,
  AF_LEAK = 80, AF_EIMAX = 81, AF_STRIDE = 96
};
enum {
  S_HASPREV = 0, S_PREV = 1, S_RATE = 3, S_HASST = 5, S_ST_T = 6, S_ST_Q = 7, S_ST_QD = 9,
  S_ERR = 11, S_TRIG = 19, S_TH = 24, S_EI = 29, S_RAW = 31, S_HASRAW = 46, S_THU = 47,
  S_HASMSG = 52, S_MSG = 53, S_SENDER = 58, S_OWN = 59, S_NOW = 60, S_QHEAD = 61, S_QCOUNT = 62,
  S_SENT = 63, S_DELIV = 64, S_STRIDE = 72
};
/* A recorded row's widths per arm: the state's q, q' and the controller's raw state (its channels). */
enum { W_JOINT = S_ERR - S_ST_Q, W_RAW = S_HASRAW - S_RAW };
_Static_assert(W_JOINT == 4, "a recorded row stores q and q' of two joints, one by one below");
enum { SG_POSTED = 0, SG_LOGROWS = 1, SG_ARMS = 8 };
enum { HL_OK = 0, HL_NONFINITE = 1, HL_TORQUE = 2, HL_SINGULAR = 3 };

/* ---- trajectories (visionsync/trajectories.py) ---- */
static void cubic(const double *p, double t, double *o) {
  double s1 = p[0], s2 = p[1], e1 = p[2], e2 = p[3], T = p[4];
  if (t >= T) { o[0] = e1; o[1] = e2; o[2] = o[3] = o[4] = o[5] = 0.0; return; }
  double d1 = e1 - s1, d2 = e2 - s2;
  if (t < 0.0) { o[0] = s1; o[1] = s2; o[2] = o[3] = o[4] = o[5] = 0.0; return; }
  double tau = t / T;
  double h = tau * tau * (3.0 - 2.0 * tau);
  double hd = 6.0 * tau * (1.0 - tau) / T;
  double hdd = (6.0 - 12.0 * tau) / (T * T);
  o[0] = s1 + d1 * h; o[1] = s2 + d2 * h; o[2] = d1 * hd; o[3] = d2 * hd; o[4] = d1 * hdd; o[5] = d2 * hdd;
}

static void trajectory(int kind, int head0, const double *p, double t, double *o) {
  if (kind == 0) { /* Sinusoid: amplitude, omega, phase, offset */
    double a1 = p[0], a2 = p[1], w = p[2], ph = p[3], o1 = p[4], o2 = p[5];
    double s = sin(w * t + ph), c = cos(w * t + ph);
    o[0] = o1 + a1 * s; o[1] = o2 + a2 * s; o[2] = a1 * w * c; o[3] = a2 * w * c;
    o[4] = -a1 * w * w * s; o[5] = -a2 * w * w * s;
    return;
  }
  if (kind == 1) { cubic(p, t, o); return; }
  /* GraspPoint over a cubic object path: p[0..4] the path, then _dx, _dy, _c, _s */
  double q[6];
  cubic(p, t, q);
  double dx = q[0] + p[5], dy = q[1] + p[6];
  if (head0) { o[0] = dx; o[1] = dy; o[2] = q[2]; o[3] = q[3]; o[4] = q[4]; o[5] = q[5]; return; }
  double c = p[7], s = p[8];
  o[0] = c * dx + s * dy; o[1] = -s * dx + c * dy;
  o[2] = c * q[2] + s * q[3]; o[3] = -s * q[2] + c * q[3];
  o[4] = c * q[4] + s * q[5]; o[5] = -s * q[4] + c * q[5];
}

/* ---- one arm's controller: measure (the message) ---- */
static void measure(const int64_t *ai, const double *af, double *st, double now, double *msg) {
  double tr[6], *err = st + S_ERR;
  trajectory((int)ai[AI_TRAJ], (int)ai[AI_HEAD0], af + AF_TRAJ, now, tr);
  double p1 = tr[0], p2 = tr[1], v1 = tr[2], v2 = tr[3], a1 = tr[4], a2 = tr[5];
  double q1 = st[S_ST_Q], q2 = st[S_ST_Q + 1], w1 = st[S_ST_QD], w2 = st[S_ST_QD + 1];
  if (ai[AI_SURFACE] == 0) { /* JointSurface.error */
    err[0] = q1 - p1; err[1] = q2 - p2; err[2] = w1 - v1; err[3] = w2 - v2;
  } else { /* TaskSurface.error, x = fk(q), x_dot = J q_dot */
    double l1 = af[AF_L1], l2 = af[AF_L2];
    double q12 = q1 + q2;
    double c1 = cos(q1), s1 = sin(q1), c12 = cos(q12), s12 = sin(q12);
    double *trig = st + S_TRIG;
    trig[0] = c1; trig[1] = s1; trig[2] = c12; trig[3] = s12; trig[4] = sin(q2);
    double x1 = l1 * c1 + l2 * c12;
    double x2 = l1 * s1 + l2 * s12;
    double w12 = w1 + w2;
    double xd1 = -l1 * s1 * w1 - l2 * s12 * w12;
    double xd2 = l1 * c1 * w1 + l2 * c12 * w12;
    err[0] = x1 - p1; err[1] = x2 - p2; err[2] = xd1 - v1; err[3] = xd2 - v2;
  }
  err[4] = v1; err[5] = v2; err[6] = a1; err[7] = a2;
  double e1 = err[0], e2 = err[1], ed1 = err[2], ed2 = err[3];
  if (ai[AI_ROTATE]) { /* _to_task */
    double c = af[AF_ROT], s = af[AF_ROT + 1];
    double t1 = c * e1 - s * e2, t2 = s * e1 + c * e2;
    e1 = t1; e2 = t2;
    t1 = c * ed1 - s * ed2; t2 = s * ed1 + c * ed2;
    ed1 = t1; ed2 = t2;
  }
  msg[0] = st[S_ST_T]; msg[1] = e1; msg[2] = e2; msg[3] = ed1; msg[4] = ed2;
}

static double clamp1(double r) { /* max(-1.0, min(1.0, r)) as Python evaluates it */
  double m = (r < 1.0) ? r : 1.0; /* min(1.0, r): r if r < 1.0 else 1.0 */
  return (m > -1.0) ? m : -1.0;   /* max(-1.0, m): m if m > -1.0 else -1.0 */
}

/* ---- one arm's controller: torque law and state update. Returns HL_OK or HL_SINGULAR. ---- */
static int torque(const int64_t *ai, const double *af, double *st, const double *peer, double dt,
                  double *tau_out) {
  const double *err = st + S_ERR;
  double e1 = err[0], e2 = err[1], ed1 = err[2], ed2 = err[3];
  double vd1 = err[4], vd2 = err[5], ad1 = err[6], ad2 = err[7];
  const double *L = af + AF_LAM;
  double L0 = L[0], L1 = L[1], L2 = L[2], L3 = L[3];
  int active = (int)ai[AI_CPL];
  double ei1 = st[S_EI], ei2 = st[S_EI + 1];
  double eps1, eps2, epsd1, epsd2, peer_age;
  if (active && peer != NULL) {
    double p1 = peer[1], p2 = peer[2], pd1 = peer[3], pd2 = peer[4];
    if (ai[AI_ROTATE]) { /* _from_task */
      double c = af[AF_ROT], s = af[AF_ROT + 1];
      double t1 = c * p1 + s * p2, t2 = -s * p1 + c * p2;
      p1 = t1; p2 = t2;
      t1 = c * pd1 + s * pd2; t2 = -s * pd1 + c * pd2;
      pd1 = t1; pd2 = t2;
    }
    eps1 = e1 - p1; eps2 = e2 - p2;
    epsd1 = ed1 - pd1; epsd2 = ed2 - pd2;
    peer_age = st[S_NOW] - peer[0];
  } else {
    eps1 = eps2 = epsd1 = epsd2 = 0.0;
    peer_age = NAN;
  }
  double vr1, vr2, ar1, ar2;
  if (active) {
    const double *B = af + AF_BETA;
    double B0 = B[0], B1 = B[1], B2 = B[2], B3 = B[3];
    double be1 = B0 * eps1 + B1 * eps2, be2 = B2 * eps1 + B3 * eps2;
    double bed1 = B0 * epsd1 + B1 * epsd2, bed2 = B2 * epsd1 + B3 * epsd2;
    double E1 = e1 + B0 * ei1 + B1 * ei2;
    double E2 = e2 + B2 * ei1 + B3 * ei2;
    vr1 = vd1 - be1 - (L0 * E1 + L1 * E2);
    vr2 = vd2 - be2 - (L2 * E1 + L3 * E2);
    double g1 = ed1 + be1, g2 = ed2 + be2;
    ar1 = ad1 - bed1 - (L0 * g1 + L1 * g2);
    ar2 = ad2 - bed2 - (L2 * g1 + L3 * g2);
  } else {
    vr1 = vd1 - (L0 * e1 + L1 * e2);
    vr2 = vd2 - (L2 * e1 + L3 * e2);
    ar1 = ad1 - (L0 * ed1 + L1 * ed2);
    ar2 = ad2 - (L2 * ed1 + L3 * ed2);
  }
  double q1 = st[S_ST_Q], q2 = st[S_ST_Q + 1], w1 = st[S_ST_QD], w2 = st[S_ST_QD + 1];
  double qr1, qr2, qrr1, qrr2;
  if (ai[AI_SURFACE] == 0) {
    qr1 = vr1; qr2 = vr2; qrr1 = ar1; qrr2 = ar2;
  } else { /* TaskSurface.reference */
    const double *trig = st + S_TRIG;
    double c1 = trig[0], s1 = trig[1], c12 = trig[2], s12 = trig[3], s2 = trig[4];
    if (!(fabs(s2) > af[AF_MARGIN])) return HL_SINGULAR;
    double l1 = af[AF_L1], l2 = af[AF_L2];
    double inv = 1.0 / (l1 * l2 * s2);
    double A0 = l2 * c12 * inv, A1 = l2 * s12 * inv;
    double A2 = (-l1 * c1 - l2 * c12) * inv, A3 = (-l1 * s1 - l2 * s12) * inv;
    qr1 = A0 * vr1 + A1 * vr2;
    qr2 = A2 * vr1 + A3 * vr2;
    double w12 = w1 + w2;
    double jd1 = -(l1 * c1 * w1 + l2 * c12 * w12) * qr1 - l2 * c12 * w12 * qr2;
    double jd2 = -(l1 * s1 * w1 + l2 * s12 * w12) * qr1 - l2 * s12 * w12 * qr2;
    double b1 = ar1 - jd1, b2 = ar2 - jd2;
    qrr1 = A0 * b1 + A1 * b2;
    qrr2 = A2 * b1 + A3 * b2;
  }
  double s1 = w1 - qr1, s2 = w2 - qr2;
  /* RegressorModel.rows */
  int np = (int)ai[AI_NP];
  double y1[5], y2[5];
  {
    double sn2 = sin(q2), cs2 = cos(q2);
    double y13 = (2.0 * qrr1 + qrr2) * cs2 - sn2 * (w2 * qr1 + (w1 + w2) * qr2);
    double y23 = qrr1 * cs2 + sn2 * w1 * qr1;
    y1[0] = qrr1; y1[1] = qrr2; y1[2] = y13;
    y2[0] = 0.0; y2[1] = qrr1 + qrr2; y2[2] = y23;
    if (np == 5) {
      double gx = af[AF_GRAV], gy = af[AF_GRAV + 1];
      double a1 = gx * sin(q1) - gy * cos(q1);
      double a12 = gx * sin(q1 + q2) - gy * cos(q1 + q2);
      y1[3] = a1; y1[4] = a12; y2[3] = 0.0; y2[4] = a12;
    }
  }
  double *th = st + S_TH;
  const double *K = af + AF_KD;
  double K0 = K[0], K1 = K[1], K2 = K[2], K3 = K[3];
  double r1 = 0.0, r2 = 0.0;
  if (ai[AI_ROBUST] == 1) { /* SignRobust */
    double k1 = af[AF_RK], k2 = af[AF_RK + 1];
    r1 = (s1 != 0.0) ? -copysign(k1, s1) : 0.0;
    r2 = (s2 != 0.0) ? -copysign(k2, s2) : 0.0;
  } else if (ai[AI_ROBUST] == 2) { /* SaturationRobust */
    double k1 = af[AF_RK], k2 = af[AF_RK + 1], p1 = af[AF_RPHI], p2 = af[AF_RPHI + 1];
    double rr1 = s1 / p1, rr2 = s2 / p2;
    r1 = -k1 * clamp1(rr1);
    r2 = -k2 * clamp1(rr2);
  }
  double yt1, yt2;
  if (np == 3) {
    yt1 = y1[0] * th[0] + y1[1] * th[1] + y1[2] * th[2];
    yt2 = y2[0] * th[0] + y2[1] * th[1] + y2[2] * th[2];
  } else { /* sum([a * b ...]) starts from 0 */
    yt1 = 0.0; yt2 = 0.0;
    for (int j = 0; j < np; j++) yt1 += y1[j] * th[j];
    for (int j = 0; j < np; j++) yt2 += y2[j] * th[j];
  }
  double tau1 = yt1 - (K0 * s1 + K1 * s2) + r1;
  double tau2 = yt2 - (K2 * s1 + K3 * s2) + r2;
  if (ai[AI_KEPS]) {
    const double *C = af + AF_KEPS;
    double f1 = -(C[0] * eps1 + C[1] * eps2), f2 = -(C[2] * eps1 + C[3] * eps2);
    double c1, c2;
    if (ai[AI_SURFACE] == 0) {
      c1 = f1; c2 = f2;
    } else { /* TaskSurface.to_torque: J^T f */
      const double *trig = st + S_TRIG;
      double cc1 = trig[0], ss1 = trig[1], cc12 = trig[2], ss12 = trig[3];
      double l1 = af[AF_L1], l2 = af[AF_L2];
      double j11 = -l1 * ss1 - l2 * ss12, j12 = -l2 * ss12;
      double j21 = l1 * cc1 + l2 * cc12, j22 = l2 * cc12;
      c1 = j11 * f1 + j21 * f2;
      c2 = j12 * f1 + j22 * f2;
    }
    tau1 += c1;
    tau2 += c2;
  }
  double *raw = st + S_RAW;
  raw[0] = e1; raw[1] = e2; raw[2] = ed1; raw[3] = ed2; raw[4] = eps1; raw[5] = eps2;
  raw[6] = ei1; raw[7] = ei2; raw[8] = s1; raw[9] = s2; raw[10] = qr1; raw[11] = qr2;
  raw[12] = tau1; raw[13] = tau2; raw[14] = peer_age;
  st[S_HASRAW] = 1.0;
  for (int j = 0; j < np; j++) st[S_THU + j] = th[j];
  /* adaptation.update */
  if (ai[AI_ADAPT] == 1 && !(s1 * s1 + s2 * s2 <= af[AF_DZ2])) {
    int g = (int)ai[AI_GAMMA];
    if (g == 0) { /* diagonal, three parameters, no bounds (unrolled) */
      const double *gd = af + AF_GDIAG;
      th[0] -= dt * gd[0] * (y1[0] * s1 + y2[0] * s2);
      th[1] -= dt * gd[1] * (y1[1] * s1 + y2[1] * s2);
      th[2] -= dt * gd[2] * (y1[2] * s1 + y2[2] * s2);
    } else {
      double grad[5];
      for (int j = 0; j < np; j++) grad[j] = y1[j] * s1 + y2[j] * s2;
      if (g == 1) {
        for (int j = 0; j < np; j++) th[j] -= dt * af[AF_GDIAG + j] * grad[j];
      } else {
        for (int j = 0; j < np; j++) {
          double acc = 0.0;
          for (int l = 0; l < np; l++) acc += af[AF_GFULL + j * np + l] * grad[l];
          th[j] -= dt * acc;
        }
      }
      if (ai[AI_LOWER])
        for (int j = 0; j < np; j++) if (th[j] < af[AF_LOWER + j]) th[j] = af[AF_LOWER + j];
      if (ai[AI_UPPER])
        for (int j = 0; j < np; j++) if (th[j] > af[AF_UPPER + j]) th[j] = af[AF_UPPER + j];
    }
  }
  if (active) { /* CrossCoupling.integrate: none, leak or clamp (controller.coupling.antiwindup) */
    int aw = (int)ai[AI_WINDUP];
    if (aw == 0) {
      st[S_EI] += eps1 * dt; st[S_EI + 1] += eps2 * dt;
    } else if (aw == 1) {
      double sg = af[AF_LEAK];
      st[S_EI] += (eps1 - sg * st[S_EI]) * dt;
      st[S_EI + 1] += (eps2 - sg * st[S_EI + 1]) * dt;
    } else { /* min(max(v, -L), L) as Python evaluates it */
      double lim = af[AF_EIMAX];
      for (int j = 0; j < 2; j++) {
        double v = st[S_EI + j] + (j ? eps2 : eps1) * dt;
        double m = (-lim > v) ? -lim : v; /* max(v, -L): -L if -L > v else v */
        st[S_EI + j] = (lim < m) ? lim : m; /* min(m, L): L if L < m else m */
      }
    }
  }
  tau_out[0] = tau1;
  tau_out[1] = tau2;
  return HL_OK;
}

/* ---- the link with a fixed delay (visionsync/control/link.py, visionsync/delay.py) ----
 * Each receiver's messages wait in arrival order (the fixed delay keeps the send order, which is
 * the capture order of its one sender) and are delivered when the receiver asks for its peer's
 * message, each logged as the link stream's row (t, receiver, t_capture, e1, e2). */
static int post_delayed(double *S, double *Q, long long qcap, int b, const double *msg, int sender,
                        double t_sent, double delay) {
  double *sb = S + SG_ARMS + b * S_STRIDE;
  long long head = (long long)sb[S_QHEAD], count = (long long)sb[S_QCOUNT];
  if (count >= qcap) return -1;
  double *e = Q + ((long long)b * qcap + (head + count) % qcap) * Q_STRIDE; /* a ring */
  e[Q_ARRIVAL] = t_sent + delay;
  memcpy(e + Q_MSG, msg, 5 * sizeof(double));
  e[Q_SENDER] = (double)sender;
  sb[S_QCOUNT] = (double)(count + 1);
  sb[S_SENT] += 1.0;
  return 0;
}

static int deliver_delayed(double *S, double *Q, long long qcap, double *L, long long lcap, int a, double t) {
  double *sa = S + SG_ARMS + a * S_STRIDE;
  long long head = (long long)sa[S_QHEAD], count = (long long)sa[S_QCOUNT];
  while (count > 0) {
    const double *e = Q + ((long long)a * qcap + head) * Q_STRIDE;
    if (e[Q_ARRIVAL] > t + 1e-12) break;
    if ((long long)S[SG_LOGROWS] >= lcap) return -1;
    double *l = L + (long long)S[SG_LOGROWS] * L_STRIDE;
    l[0] = t; l[1] = (double)a; l[2] = e[Q_MSG]; l[3] = e[Q_MSG + 1]; l[4] = e[Q_MSG + 2];
    S[SG_LOGROWS] += 1.0;
    if (sa[S_HASMSG] == 0.0 || e[Q_MSG] >= sa[S_MSG]) {
      sa[S_HASMSG] = 1.0;
      memcpy(sa + S_MSG, e + Q_MSG, 5 * sizeof(double));
      sa[S_SENDER] = e[Q_SENDER];
    }
    sa[S_DELIV] += 1.0;
    head = (head + 1) % qcap; count--;
  }
  sa[S_QHEAD] = (double)head;
  sa[S_QCOUNT] = (double)count;
  return 0;
}

/* ---- the loop ---- */
static PyObject *run(PyObject *self, PyObject *args) {
  unsigned long long maddr, daddr;
  Py_buffer bgi, bgf, bai, baf, bst, brec, bq, bl;
  long long k0, k1, row0;
  if (!PyArg_ParseTuple(args, "KKw*w*w*w*w*w*w*w*LLL", &maddr, &daddr, &bgi, &bgf, &bai, &baf, &bst, &brec,
                        &bq, &bl, &row0, &k0, &k1))
    return NULL;
  PyObject *out = NULL;
  if (step_fn == NULL) {
    PyErr_SetString(PyExc_RuntimeError, "hotloop.init() was not called");
    goto done;
  }
  const mjModel *m = (const mjModel *)(uintptr_t)maddr;
  mjData *d = (mjData *)(uintptr_t)daddr;
  const int64_t *gi = (const int64_t *)bgi.buf;
  const double *gf = (const double *)bgf.buf;
  const int64_t *AI = (const int64_t *)bai.buf;
  const double *AF = (const double *)baf.buf;
  double *S = (double *)bst.buf;
  double *rec = (double *)brec.buf;
  double *Q = (double *)bq.buf, *L = (double *)bl.buf;
  int delayed = (int)gi[G_LINK];
  long long qcap = gi[G_QCAP];
  double delay = gf[GF_DELAY];
  long long lcap = (long long)(bl.len / (Py_ssize_t)sizeof(double)) / L_STRIDE;
  int n_arms = (int)gi[G_NARMS], nq = (int)gi[G_NQ], nv = (int)gi[G_NV];
  long long n_ticks = gi[G_NTICKS], c_steps = gi[G_CSTEPS], rec_every = gi[G_RECEVERY];
  long long width = gi[G_WIDTH];
  long long cap = (long long)(brec.len / (Py_ssize_t)sizeof(double)) / width;
  int extrap = (int)gi[G_EXTRAP];
  double dt = gf[GF_DT], tlimit = gf[GF_TLIMIT];
  if ((long long)(bq.len / (Py_ssize_t)sizeof(double)) < (long long)n_arms * qcap * Q_STRIDE && delayed) {
    PyErr_SetString(PyExc_RuntimeError, "hotloop: the link's queue buffer is too small");
    goto done;
  }
  long long row = row0;
  int code = HL_OK, arm = -1;
  long long k = k0;
  for (k = k0; k < k1; k++) {
    /* Ctrl-C and SIGTERM reach their Python handlers within 1024 ticks, as between two ticks of
     * the Python loop (the handler's exception propagates; the run is abandoned). */
    if ((k - k0) % 1024 == 1023 && PyErr_CheckSignals() != 0) goto done;
    double t = d->time;
    long long n = k * c_steps;
    const double *ql = d->qpos, *vl = d->qvel;
    double sq = 0.0, sv = 0.0;
    for (int i = 0; i < nq; i++) sq += ql[i];
    for (int i = 0; i < nv; i++) sv += vl[i];
    if (!isfinite(sq + sv)) { code = HL_NONFINITE; break; }
    /* sensors due now, handed at once to the pass-through estimators */
    for (int a = 0; a < n_arms; a++) {
      const int64_t *ai = AI + a * AI_STRIDE;
      const double *af = AF + a * AF_STRIDE;
      double *st = S + SG_ARMS + a * S_STRIDE;
      long long period = ai[AI_PERIOD], phase = ai[AI_PHASE];
      if (!(n >= phase && (n - phase) % period == 0)) continue;
      double m1, m2, r1, r2;
      if (ai[AI_SENSOR] == 0) {
        m1 = ql[ai[AI_I1]]; m2 = ql[ai[AI_I2]];
        r1 = vl[ai[AI_J1]]; r2 = vl[ai[AI_J2]];
      } else {
        double res = af[AF_RES];
        /* + 0.0: Python's round() gives an int, so a count of zero is +0.0 there; nearbyint
           gives -0.0 for a small negative angle, which the recorded q_meas would keep. */
        m1 = res * (nearbyint(ql[ai[AI_I1]] / res) + 0.0);
        m2 = res * (nearbyint(ql[ai[AI_I2]] / res) + 0.0);
        if (st[S_HASPREV] == 0.0) {
          r1 = r2 = 0.0;
        } else {
          double al = af[AF_ALPHA], T = af[AF_T];
          r1 = st[S_RATE] + al * ((m1 - st[S_PREV]) / T - st[S_RATE]);
          r2 = st[S_RATE + 1] + al * ((m2 - st[S_PREV + 1]) / T - st[S_RATE + 1]);
        }
        st[S_HASPREV] = 1.0; st[S_PREV] = m1; st[S_PREV + 1] = m2;
        st[S_RATE] = r1; st[S_RATE + 1] = r2;
      }
      /* PassThrough.update: finite angles (always, the state is finite), rates kept if not finite */
      if (!(isfinite(m1) && isfinite(m2))) continue;
      if (!(isfinite(r1) && isfinite(r2))) {
        if (st[S_HASST] != 0.0) { r1 = st[S_ST_QD]; r2 = st[S_ST_QD + 1]; } else { r1 = r2 = 0.0; }
      }
      st[S_HASST] = 1.0; st[S_ST_T] = t;
      st[S_ST_Q] = m1; st[S_ST_Q + 1] = m2; st[S_ST_QD] = r1; st[S_ST_QD + 1] = r2;
    }
    /* measure and post on the ideal link: each message reaches every other arm at once */
    for (int a = 0; a < n_arms; a++) {
      double *st = S + SG_ARMS + a * S_STRIDE;
      if (st[S_HASST] == 0.0) continue;
      double msg[5];
      st[S_NOW] = t;
      measure(AI + a * AI_STRIDE, AF + a * AF_STRIDE, st, t, msg);
      if (delayed) {
        for (int b = 0; b < n_arms; b++) {
          if (b != a && post_delayed(S, Q, qcap, b, msg, a, t, delay) != 0) {
            PyErr_SetString(PyExc_RuntimeError, "hotloop: the link's queue is full");
            goto done;
          }
        }
        continue;
      }
      for (int b = 0; b < n_arms; b++) {
        if (b == a) continue;
        double *sb = S + SG_ARMS + b * S_STRIDE;
        if (sb[S_HASMSG] == 0.0 || msg[0] >= sb[S_MSG]) {
          sb[S_HASMSG] = 1.0;
          memcpy(sb + S_MSG, msg, sizeof msg);
          sb[S_SENDER] = (double)a;
        }
      }
      S[SG_POSTED] += 1.0;
      st[S_OWN] += 1.0;
    }
    /* torques */
    for (int a = 0; a < n_arms; a++) {
      const int64_t *ai = AI + a * AI_STRIDE;
      double *st = S + SG_ARMS + a * S_STRIDE;
      if (st[S_HASST] == 0.0) { d->ctrl[ai[AI_A1]] = d->ctrl[ai[AI_A2]] = 0.0; continue; }
      double peer[5], *pp = NULL;
      if (delayed && deliver_delayed(S, Q, qcap, L, lcap, a, t) != 0) {
        PyErr_SetString(PyExc_RuntimeError, "hotloop: the link's log is full");
        goto done;
      }
      if (st[S_HASMSG] != 0.0) {
        memcpy(peer, st + S_MSG, sizeof peer);
        if (extrap) {
          double age = t - peer[0];
          if (age > 0.0) { peer[1] = peer[1] + age * peer[3]; peer[2] = peer[2] + age * peer[4]; }
        }
        pp = peer;
      }
      double tau[2];
      if (torque(ai, AF + a * AF_STRIDE, st, pp, dt, tau) != HL_OK) { code = HL_SINGULAR; arm = a; break; }
      if (!(fabs(tau[0]) <= tlimit && fabs(tau[1]) <= tlimit)) { code = HL_TORQUE; arm = a; break; }
      d->ctrl[ai[AI_A1]] = tau[0];
      d->ctrl[ai[AI_A2]] = tau[1];
    }
    if (code != HL_OK) break;
    if (k % rec_every == 0) {
      if (row >= cap) {
        PyErr_SetString(PyExc_RuntimeError, "hotloop: the record buffer is full");
        goto done;
      }
      double *r = rec + row * width;
      *r++ = t;
      for (int i = 0; i < nq; i++) *r++ = ql[i];
      for (int i = 0; i < nv; i++) *r++ = vl[i];
      for (int a = 0; a < n_arms; a++) {
        const int64_t *ai = AI + a * AI_STRIDE;
        double *st = S + SG_ARMS + a * S_STRIDE;
        int np = (int)ai[AI_NP];
        if (st[S_HASST] == 0.0) {
          for (int j = 0; j < W_JOINT + W_RAW + np; j++) *r++ = NAN;
          continue;
        }
        *r++ = st[S_ST_Q]; *r++ = st[S_ST_Q + 1]; *r++ = st[S_ST_QD]; *r++ = st[S_ST_QD + 1];
        for (int j = 0; j < W_RAW; j++) *r++ = st[S_RAW + j];
        for (int j = 0; j < np; j++) *r++ = st[S_THU + j];
      }
      row++;
    }
    if (k == n_ticks) { k++; break; }
    for (long long i = 0; i < c_steps; i++) step_fn(m, d);
  }
  out = Py_BuildValue("iiLL", code, arm, k, row);
done:
  PyBuffer_Release(&bgi); PyBuffer_Release(&bgf); PyBuffer_Release(&bai); PyBuffer_Release(&baf);
  PyBuffer_Release(&bst); PyBuffer_Release(&brec); PyBuffer_Release(&bq); PyBuffer_Release(&bl);
  return out;
}

/* init(path of libmujoco, address of an MjData, its qpos, qvel and ctrl addresses): find mj_step
 * and check that the headers built against describe the library loaded (the version, and where
 * the data's arrays are). */
static PyObject *init(PyObject *self, PyObject *args) {
  const char *path;
  unsigned long long daddr, qpos, qvel, ctrl;
  if (!PyArg_ParseTuple(args, "sKKKK", &path, &daddr, &qpos, &qvel, &ctrl)) return NULL;
  void *h = dlopen(path, RTLD_NOW | RTLD_NOLOAD);
  if (h == NULL) h = dlopen(path, RTLD_NOW);
  if (h == NULL) {
    PyErr_Format(PyExc_ImportError, "cannot load %s: %s", path, dlerror());
    return NULL;
  }
  mj_version_fn version = (mj_version_fn)dlsym(h, "mj_version");
  mj_step_fn stp = (mj_step_fn)dlsym(h, "mj_step");
  if (version == NULL || stp == NULL) {
    PyErr_Format(PyExc_ImportError, "%s has no mj_step/mj_version", path);
    return NULL;
  }
  if (version() != mjVERSION_HEADER) {
    PyErr_Format(PyExc_ImportError,
                 "built against MuJoCo headers %d, the library loaded is %d: reinstall visionsync",
                 mjVERSION_HEADER, version());
    return NULL;
  }
  const mjData *d = (const mjData *)(uintptr_t)daddr;
  if ((uintptr_t)d->qpos != qpos || (uintptr_t)d->qvel != qvel || (uintptr_t)d->ctrl != ctrl) {
    PyErr_SetString(PyExc_ImportError, "mjData's layout differs from the headers built against");
    return NULL;
  }
  step_fn = stp;
  return PyLong_FromLong(version());
}

/* bare(model, data, n): n mj_step calls from C (the benchmark's reference loop). */
static PyObject *bare(PyObject *self, PyObject *args) {
  unsigned long long maddr, daddr;
  long long n;
  if (!PyArg_ParseTuple(args, "KKL", &maddr, &daddr, &n)) return NULL;
  if (step_fn == NULL) {
    PyErr_SetString(PyExc_RuntimeError, "hotloop.init() was not called");
    return NULL;
  }
  for (long long i = 0; i < n; i++) step_fn((const mjModel *)(uintptr_t)maddr, (mjData *)(uintptr_t)daddr);
  Py_RETURN_NONE;
}

static PyMethodDef methods[] = {
  {"init", init, METH_VARARGS, "Bind mj_step of the loaded libmujoco; check the headers match it."},
  {"run", run, METH_VARARGS, "Run control ticks [k0, k1) of a packed experiment."},
  {"bare", bare, METH_VARARGS, "n mj_step calls from C."},
  {NULL, NULL, 0, NULL},
};

static struct PyModuleDef module = {PyModuleDef_HEAD_INIT, "_hotloop", NULL, -1, methods};

PyMODINIT_FUNC PyInit__hotloop(void) { return PyModule_Create(&module); }
