"""Stability and passivity analyses: results with certificates, no figures or reports.

One LTI analysis stack, for any python-control system, continuous or discrete:

- :mod:`.lti`: a realization as arrays (:class:`LTIArrays`) and the frequency sweep;
- :mod:`.kyp`: the KYP LMI (one builder for both time domains, ν and ρ), its
  scaling, its SDPs on Clarabel and the one re-check (:class:`KYPCertificate`);
- :mod:`.storage`: a passivity storage by a ladder of KYP formulations;
- :mod:`.lti_stability`, :mod:`.lti_passivity`: :func:`check_stability` and
  :func:`check_passivity`, each verdict with its certificate or witness;
- :mod:`.verdicts`: the verdict enums (their values are the report text).

The column's analyses call it:

- :mod:`.ports`: the steering column's one-port systems (the structural
  reduction, the mechanical energy storage);
- :mod:`.passivity`: the column's passivity verdict, the IFP index to δ (its
  bisection on strict certificates) and the energy runs;
- :mod:`.stability`: the unbounded Nash closed loop, its Lyapunov
  certificates, simulated decay runs and the plant's poles.

The reports built on them live in :mod:`hsc_verify.reports.stability` and
:mod:`hsc_verify.reports.passivity`.
"""

from .kyp import KYPCertificate as KYPCertificate
from .kyp import Problem as Problem
from .kyp import kyp_lmi as kyp_lmi
from .kyp import scale_system as scale_system
from .kyp import solve_kyp as solve_kyp
from .lti import FrequencySweep as FrequencySweep
from .lti import LTIArrays as LTIArrays
from .lti import frequency_sweep as frequency_sweep
from .lti import lti_arrays as lti_arrays
from .lti_passivity import PassivityCheck as PassivityCheck
from .lti_passivity import PassivityIndex as PassivityIndex
from .lti_passivity import PassivityWitness as PassivityWitness
from .lti_passivity import check_passivity as check_passivity
from .lti_stability import BoundaryPole as BoundaryPole
from .lti_stability import LyapunovSolution as LyapunovSolution
from .lti_stability import MarginalCertificate as MarginalCertificate
from .lti_stability import Mode as Mode
from .lti_stability import StabilityCheck as StabilityCheck
from .lti_stability import check_stability as check_stability
from .passivity import PassivityResult as PassivityResult
from .passivity import hand_energy_run as hand_energy_run
from .passivity import ifp_index as ifp_index
from .passivity import passivity_verdict as passivity_verdict
from .passivity import port_sweep as port_sweep
from .passivity import strict_certificate as strict_certificate
from .ports import PORTS as PORTS
from .ports import PortSystem as PortSystem
from .ports import energy_certificate as energy_certificate
from .ports import port_system as port_system
from .stability import ClosedLoop as ClosedLoop
from .stability import DecayRun as DecayRun
from .stability import LyapunovCertificate as LyapunovCertificate
from .stability import block_matrices as block_matrices
from .stability import closed_loop as closed_loop
from .stability import lyapunov_certificate as lyapunov_certificate
from .stability import nash_feedback as nash_feedback
from .stability import plant_poles as plant_poles
from .stability import simulate_decay as simulate_decay
from .stability import zero_reference as zero_reference
from .verdicts import PassivityVerdict as PassivityVerdict
from .verdicts import StabilityVerdict as StabilityVerdict

__all__ = [
    "PORTS",
    "BoundaryPole",
    "ClosedLoop",
    "DecayRun",
    "FrequencySweep",
    "KYPCertificate",
    "LTIArrays",
    "LyapunovCertificate",
    "LyapunovSolution",
    "MarginalCertificate",
    "Mode",
    "PassivityCheck",
    "PassivityIndex",
    "PassivityResult",
    "PassivityVerdict",
    "PassivityWitness",
    "PortSystem",
    "Problem",
    "StabilityCheck",
    "StabilityVerdict",
    "block_matrices",
    "check_passivity",
    "check_stability",
    "closed_loop",
    "energy_certificate",
    "frequency_sweep",
    "hand_energy_run",
    "ifp_index",
    "kyp_lmi",
    "lti_arrays",
    "lyapunov_certificate",
    "nash_feedback",
    "passivity_verdict",
    "plant_poles",
    "port_sweep",
    "port_system",
    "scale_system",
    "simulate_decay",
    "solve_kyp",
    "strict_certificate",
    "zero_reference",
]
