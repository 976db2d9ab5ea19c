# tests/ci_lib.sh - the rule of tests/ci.hpp for the test scripts: in CI (CI=true or 1) a part that
# cannot run fails, unless RADIOSITY_ALLOW_SKIP (comma-separated: sponza, mpi, avx2, avx512) names it.
# must_run NAME: status 0 where a missing NAME must fail.
must_run() {
  case "${CI:-}" in true | TRUE | True | 1) ;; *) return 1 ;; esac
  case ",${RADIOSITY_ALLOW_SKIP:-}," in *",$1,"*) return 1 ;; esac
  return 0
}
