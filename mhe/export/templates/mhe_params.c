/* shared by the solvers' sources (mhe_params.c): the baked-in parameters, and how a
   step takes its new stages */
void ${prefix}_default_params(${prefix}_params* prm) {
    static const double cpar[MHE_NCPAR_A] = MHE_DEFAULT_CPAR;
    static const double theta[MHE_NTHETA_A] = MHE_DEFAULT_THETA;
    static const double sqrt_q[NW] = MHE_DEFAULT_SQRT_Q;
    static const double x_lb[NX] = MHE_DEFAULT_X_LB, x_ub[NX] = MHE_DEFAULT_X_UB;
    static const double c_lb[MHE_NC_A] = MHE_DEFAULT_C_LB, c_ub[MHE_NC_A] = MHE_DEFAULT_C_UB;
    int i;
    memset(prm, 0, sizeof *prm);
    memcpy(prm->cpar, cpar, sizeof cpar);
    memcpy(prm->theta, theta, sizeof theta);
    memcpy(prm->sqrt_q, sqrt_q, sizeof sqrt_q);
    memcpy(prm->x_lb, x_lb, sizeof x_lb);
    memcpy(prm->x_ub, x_ub, sizeof x_ub);
    memcpy(prm->c_lb, c_lb, sizeof c_lb);
    memcpy(prm->c_ub, c_ub, sizeof c_ub);
    prm->huber_k = MHE_DEFAULT_HUBER_K;
    for (i = 0; i < NX; ++i) prm->p0[i + i * NX] = 1.0;
    prm->feas_tol = MHE_FEAS_TOL;
    prm->du_tol = MHE_DU_TOL;
    prm->inflate = MHE_INFLATE;
}

/* take count new stages into the window's buffer: 0, or 1 for input it refuses (nothing is
   taken). Once the buffer is full it slides, and the new first node's prior is the last
   window's prediction of it (m_pred, p_pred at node `at` of that window's pass), inflated where
   that window was predicted. */
static int take_stages(${prefix}_solver* s, const double* data, const double* dt, int count,
                       const double* m_pred, const double* p_pred, int at) {
    int k, slide = s->buffered == N;
    if (count < 1 || count > (slide ? N : N - s->buffered)) return 1;
    if (!all_finite(data, ND * count) || !all_finite(dt, count)) return 1;
    for (k = 0; k < count; ++k) if (!(dt[k] > 0.0)) return 1;
    if (slide) {
        memmove(s->data, s->data + ND * count, (size_t)(ND * (N - count)) * sizeof(double));
        memmove(s->dt, s->dt + count, (size_t)(N - count) * sizeof(double));
        s->buffered = N - count;
        memcpy(s->m, m_pred + (size_t)at * NX, sizeof s->m);
        memcpy(s->p, p_pred + (size_t)at * NX * NX, sizeof s->p);
        if (s->inflate_next)
            for (k = 0; k < NX * NX; ++k) s->p[k] *= s->prm.inflate;
        s->inflate_next = 0;
    }
    memcpy(s->data + ND * s->buffered, data, (size_t)(ND * count) * sizeof(double));
    memcpy(s->dt + s->buffered, dt, (size_t)count * sizeof(double));
    s->buffered += count;
    return 0;
}
