"""Execute a notebook in its own folder with nbclient, failing on the first cell that raises.
The notebook is left as it is; a second argument names a file to write the executed copy to.

    python .ci/run_notebook.py examples/notebooks/demo.ipynb [executed.ipynb]
"""

import sys
from pathlib import Path

import nbformat
from nbclient import NotebookClient

path = Path(sys.argv[1]).resolve()
notebook = nbformat.read(path, as_version=4)
client = NotebookClient(
    notebook, timeout=900, kernel_name="python3", resources={"metadata": {"path": str(path.parent)}}
)
client.execute()
if len(sys.argv) > 2:
    nbformat.write(notebook, sys.argv[2])
cells = sum(1 for c in notebook.cells if c.cell_type == "code")
print(f"{path.name}: {cells} code cells executed")
