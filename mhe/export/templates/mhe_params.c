/* the baked-in parameters (mhe_params.c, shared by the solvers' sources) */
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
