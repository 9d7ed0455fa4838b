"""Wind data: CFD case loading, the compact committed store, layout splits and symmetry augmentation."""
