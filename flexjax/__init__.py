"""flexjax: differentiable, vectorised simulation of fractional-order sliding-mode
impedance control of a single-link flexible arm (the closed loop of Fig. 3)."""

from ._batch import BatchProgram as BatchProgram
from ._batch import batch_axes as batch_axes
from ._batch import compile_batch as compile_batch
from ._batch import simulate_batch as simulate_batch
from ._batch import simulate_vmap as simulate_vmap
from ._config import SURFACES as SURFACES
from ._config import Config as Config
from ._devices import use_host_devices as use_host_devices
from ._files import atomic_path as atomic_path
from ._files import json_ready as json_ready
from ._files import save_npz_atomic as save_npz_atomic
from ._files import write_json_atomic as write_json_atomic
from ._files import write_text_atomic as write_text_atomic
from ._fingerprint import fingerprint as fingerprint
from ._fractional import GrunwaldLetnikov as GrunwaldLetnikov
from ._fractional import gl_derivative as gl_derivative
from ._fractional import gl_weights as gl_weights
from ._io import config_from_dict as config_from_dict
from ._io import config_to_dict as config_to_dict
from ._io import load_json as load_json
from ._io import params_from_dict as params_from_dict
from ._io import params_to_dict as params_to_dict
from ._metrics import DIVERGED as DIVERGED
from ._metrics import OK as OK
from ._metrics import SATURATED as SATURATED
from ._metrics import Metrics as Metrics
from ._metrics import status_name as status_name
from ._oustaloup import Oustaloup as Oustaloup
from ._oustaloup import oustaloup_response as oustaloup_response
from ._params import Band as Band
from ._params import Environment as Environment
from ._params import Gains as Gains
from ._params import Impedance as Impedance
from ._params import Params as Params
from ._params import Plant as Plant
from ._params import check_lyapunov as check_lyapunov
from ._params import preset as preset
from ._plant import PlantState as PlantState
from ._progress import Progress as Progress
from ._scenarios import Batch as Batch
from ._scenarios import grid as grid
from ._scenarios import relative_range as relative_range
from ._scenarios import sample as sample
from ._simulate import Result as Result
from ._simulate import Series as Series
from ._simulate import simulate as simulate
from ._soe import SumOfExponentials as SumOfExponentials
from ._summary import summarize as summarize
from ._trajectory import desired_trajectory as desired_trajectory

__version__ = "0.1.0"
