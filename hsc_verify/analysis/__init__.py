"""Stability and passivity analyses: results with certificates, no figures or reports.

- :mod:`.stability`: the unbounded Nash closed loop, its Lyapunov
  certificates, simulated decay runs and the plant's poles;
- :mod:`.ports`: the steering column's one-port systems (reduced, scaled);
- :mod:`.kyp`: KYP LMIs on Clarabel and their re-checked certificates;
- :mod:`.passivity`: the passivity verdict, frequency sweeps, energy runs;
- :mod:`.verdicts`: the verdict enums (their values are the report text);
- :mod:`.general_stability`, :mod:`.general_passivity` (with :mod:`.general`,
  :mod:`.general_kyp`): :func:`check_stability` and :func:`check_passivity` for
  any python-control system, continuous or discrete, each verdict with its
  certificate or witness; the column's analyses above defer to them.

The reports built on them live in :mod:`hsc_verify.reports.stability` and
:mod:`hsc_verify.reports.passivity`.
"""

from .general import FrequencySweep as FrequencySweep
from .general import LTIArrays as LTIArrays
from .general import frequency_sweep as frequency_sweep
from .general import lti_arrays as lti_arrays
from .general_passivity import PassivityCheck as PassivityCheck
from .general_passivity import PassivityIndex as PassivityIndex
from .general_passivity import PassivityWitness as PassivityWitness
from .general_passivity import check_passivity as check_passivity
from .general_stability import BoundaryPole as BoundaryPole
from .general_stability import LyapunovSolution as LyapunovSolution
from .general_stability import MarginalCertificate as MarginalCertificate
from .general_stability import Mode as Mode
from .general_stability import StabilityCheck as StabilityCheck
from .general_stability import check_stability as check_stability
from .kyp import KYPCertificate as KYPCertificate
from .kyp import Problem as Problem
from .kyp import kyp_lmi as kyp_lmi
from .kyp import scale_system as scale_system
from .kyp import solve_kyp as solve_kyp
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
