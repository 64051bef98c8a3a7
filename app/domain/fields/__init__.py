"""Static 2-D flow fields: analytic Lamb vortices and gridded (uo/vo) fields."""

from app.domain.fields.base import Bounds, FlowField, max_flow_speed
from app.domain.fields.gridded import GriddedField
from app.domain.fields.lamb import LambField, Vortex
from app.domain.fields.projection import GeoFrame

__all__ = ["Bounds", "FlowField", "GeoFrame", "GriddedField", "LambField", "Vortex", "max_flow_speed"]
